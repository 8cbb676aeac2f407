"""``compasscal apply`` holds one block's memory (compasscal.io.calibrated_csv): the blocks are consumed one at a time
and none is kept, and the rows held for the unit and magnitude checks stay within a cap however long the recording
(an even sample whose stride doubles). The resident size itself is measured in benchmarks/bench_apply_memory.py."""

import gc
import weakref

import numpy as np
import pytest

import compasscal.io.calibrated_csv as calibrated_csv
from compasscal.core.errors import InputError
from compasscal.data.calibration import Calibration
from compasscal.data.recording import Recording
from compasscal.io.calibrated_csv import EvenSample
from compasscal.simulation import simulate


def _rows(n: int) -> np.ndarray:
    return np.repeat(np.arange(n, dtype=np.float64)[:, None], 3, axis=1)


@pytest.mark.parametrize("n", [1, 7, 8 * 64, 8 * 64 + 1, 10_000])
def test_even_sample_is_every_stride_th_row_of_all_within_the_cap(n):
    rng = np.random.default_rng(3)
    sample = EvenSample(64, 8)
    rows, start = _rows(n), 0
    while start < n:   # blocks of uneven sizes, as a CSV's text blocks give
        size = int(rng.integers(1, 300))
        sample.add(rows[start:start + size])
        start += size
    held = sample.rows()
    # the smallest stride 8 * 2**k that holds every stride-th of n rows in 64
    stride = 8
    while -(-n // stride) > 64:
        stride *= 2
    assert sample.seen == n and sample.stride == stride and len(held) <= 64
    np.testing.assert_array_equal(held, rows[::stride])


def test_even_sample_of_nothing_is_empty():
    assert EvenSample(64, 8).rows().shape == (0, 3)


@pytest.fixture(scope="module")
def simulated():
    sim = simulate(3000, seed=11)
    cal = Calibration(offset=sim.truth.offset, matrix=np.linalg.inv(sim.truth.distortion),
                      field_strength=sim.truth.field_strength, units="uT", model="full", frame="accelerometer")
    return sim.recording, cal


class _Blocks:
    """``rec`` in blocks of ``size`` rows, each a fresh Recording, and which blocks were still alive when the next
    was asked for: before block k is handed out, every block before k - 1 must be gone (the writer holds only the
    block it is writing)."""

    def __init__(self, rec: Recording, size: int, scale: float = 1.0) -> None:
        self.rec, self.size, self.scale = rec, size, scale
        self.refs: list = []
        self.kept: list[int] = []   # blocks alive too long

    def __iter__(self):
        for k, start in enumerate(range(0, len(self.rec), self.size)):
            gc.collect()
            self.kept += [i for i, ref in enumerate(self.refs[:max(0, k - 1)]) if ref() is not None]
            block = Recording(mag=self.rec.mag[start:start + self.size] * self.scale, units="uT",
                              t_s=self.rec.t_s[start:start + self.size].copy())
            self.refs.append(weakref.ref(block))
            yield block
            del block


def _checked_rows(monkeypatch) -> list[int]:
    """The number of rows every magnitude check is given."""
    sizes: list[int] = []
    check = Calibration.check_magnitude

    def counted(self, calibrated, *args, **kwargs):
        sizes.append(len(calibrated))
        return check(self, calibrated, *args, **kwargs)
    monkeypatch.setattr(Calibration, "check_magnitude", counted)
    return sizes


def test_apply_consumes_the_blocks_one_at_a_time_and_keeps_none(simulated, tmp_path, monkeypatch):
    rec, cal = simulated
    monkeypatch.setattr(calibrated_csv, "_CHECK_ROWS", 50)   # 3000 rows: the check's stride doubles 8 -> 64
    checked = _checked_rows(monkeypatch)
    blocks = _Blocks(rec, 100)
    summary = calibrated_csv._write(cal, iter(blocks), tmp_path / "out.csv", streamed=True)
    assert summary.rows == 3000 and len(blocks.refs) == 30 and blocks.kept == []
    assert checked == [len(range(0, 3000, 64))]   # 47 rows, every 64th: within the cap of 50
    written = np.genfromtxt(tmp_path / "out.csv", delimiter=",", skip_header=1)
    np.testing.assert_allclose(written[:, 1:4], cal.apply(rec.mag), rtol=1e-8, atol=1e-9)   # 9 significant digits


def test_a_mismatch_is_still_refused_on_the_capped_sample(simulated, tmp_path, monkeypatch):
    """Readings 1000 times too large (nT read as uT) are refused on the sample of a capped check, as on all rows,
    and nothing is written."""
    rec, cal = simulated
    monkeypatch.setattr(calibrated_csv, "_CHECK_ROWS", 50)
    with pytest.raises(InputError, match="pass --units nT"):
        calibrated_csv._write(cal, iter(_Blocks(rec, 100, scale=1000.0)), tmp_path / "out.csv", streamed=True)
    assert not (tmp_path / "out.csv").exists()
