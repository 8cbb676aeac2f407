"""Large CSVs read in blocks (compasscal.io.csv_stream): the same recording as the whole-file reader, thinning that
keeps what the cleaning needs, and memory that does not grow with the file."""

import subprocess
import sys
import textwrap
from dataclasses import fields

import numpy as np
import pytest

import compasscal.io as cio
from compasscal.core.errors import InputError
from compasscal.io.csv import read_csv, write_table
from compasscal.io.csv_stream import (THINNED, csv_layout, read_csv_streamed, significant, thin_recording,
                                      thinning_keys)
from compasscal.data.preprocess import clean
from compasscal.simulation import simulate

#: a block of a few hundred bytes: every file below is read in many blocks
TINY_BLOCK = 300


def _simulated_csv(path, n=600, *, time_header="t", time_scale=1.0, accel_in_g=False, seed=0, delimiter=","):
    rec = simulate(n, seed=seed).recording
    accel = rec.accel_mps2 / (9.80665 if accel_in_g else 1.0)
    columns = {time_header: rec.t_s * time_scale, "mx_uT": rec.mag[:, 0], "my_uT": rec.mag[:, 1],
               "mz_uT": rec.mag[:, 2], "ax": accel[:, 0], "ay": accel[:, 1], "az": accel[:, 2],
               "gx": rec.gyro_rad_s[:, 0], "gy": rec.gyro_rad_s[:, 1], "gz": rec.gyro_rad_s[:, 2],
               "yaw_deg": rec.reference_heading_deg}
    write_table(path, columns, precision=12)
    if delimiter != ",":
        path.write_text(path.read_text().replace(",", delimiter))
    return path


def _assert_same(a, b):
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


@pytest.mark.parametrize("variant", ["plain", "time_us", "accel_g", "semicolon", "bom_crlf", "empty_cells"])
def test_block_reading_equals_whole_file_reading(tmp_path, variant):
    path = tmp_path / "rec.csv"
    if variant == "time_us":  # unit inferred from the spacing, over every block
        _simulated_csv(path, time_header="timestamp", time_scale=1e6)
    elif variant == "accel_g":
        _simulated_csv(path, accel_in_g=True)
    elif variant == "semicolon":
        _simulated_csv(path, delimiter=";")
    else:
        _simulated_csv(path)
    if variant == "bom_crlf":
        path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes().replace(b"\n", b"\r\n"))
    if variant == "empty_cells":
        lines = path.read_text().splitlines()
        lines[5] = ",".join("" if i in (1, 5) else c for i, c in enumerate(lines[5].split(",")))
        path.write_text("\n".join(lines) + "\n")
    with pytest.warns(UserWarning, match="microseconds") if variant == "time_us" else _no_warning():
        streamed = read_csv_streamed(path, block_bytes=TINY_BLOCK)
    assert streamed is not None
    with pytest.warns(UserWarning, match="microseconds") if variant == "time_us" else _no_warning():
        whole = read_csv(path)
    _assert_same(streamed, whole)
    if variant == "empty_cells":
        assert np.isnan(streamed.mag[4, 0]) and np.isnan(streamed.accel_mps2[4, 1])


@pytest.mark.parametrize("block", [50, 4096])   # a block shorter than a row (read on to its line break); longer
def test_pieces_read_into_pyarrow_memory_are_the_whole_file_readers_with_or_without_a_last_line_break(tmp_path,
                                                                                                      block):
    path = _simulated_csv(tmp_path / "rec.csv")
    text = path.read_bytes()
    assert len(text.splitlines()[1]) > 50
    for body in (text, text.rstrip(b"\n")):   # the file's last row with and without its line break
        path.write_bytes(body)
        streamed = read_csv_streamed(path, block_bytes=block)
        assert streamed is not None
        _assert_same(streamed, read_csv(path))


class _no_warning:
    def __enter__(self):
        import warnings
        self._cm = warnings.catch_warnings()
        self._cm.__enter__()
        warnings.simplefilter("error")

    def __exit__(self, *exc):
        return self._cm.__exit__(*exc)


@pytest.mark.parametrize("damage, message", [
    (lambda lines: lines.insert(7, '"1",2,3,4,5,6,7,8,9,10,11'), None),          # a quoted cell
    (lambda lines: lines.insert(7, "# a comment"), None),                           # a comment between rows
    (lambda lines: lines.__setitem__(300, lines[300] + ",1"), "different number of cells"),
    (lambda lines: lines.__setitem__(400, lines[400].replace(",", ",x", 1)), "is not a number"),
    (lambda lines: lines.insert(9, ",,,,,,,,,,"), None),                            # a row of empty cells
])
def test_anything_unusual_goes_to_the_careful_parser_with_its_message(tmp_path, monkeypatch, damage, message):
    path = _simulated_csv(tmp_path / "rec.csv")
    lines = path.read_text().splitlines()
    damage(lines)
    path.write_text("\n".join(lines) + "\n")
    assert read_csv_streamed(path, block_bytes=TINY_BLOCK) is None  # never a verdict of its own
    monkeypatch.setattr(cio, "STREAM_MIN_BYTES", 0)  # read_recording now tries blocks first
    if message:
        with pytest.raises(InputError, match=message):
            cio.read_recording(path)
        with pytest.raises(InputError, match=message):
            read_csv(path)
    else:
        _assert_same(cio.read_recording(path), read_csv(path))


def test_header_errors_are_the_whole_file_readers(tmp_path):
    path = tmp_path / "rec.csv"
    path.write_text("t,a,b,c\n" + "1,2,3,4\n" * 10)
    with pytest.raises(InputError, match="no magnetometer columns"):
        csv_layout(path)
    path.write_text("1,2,3\n4,5,6\n")
    assert csv_layout(path) is None


def test_thinned_while_reading_is_thinned_after_reading(tmp_path):
    path = _simulated_csv(tmp_path / "rec.csv", n=3000)
    streamed = read_csv_streamed(path, max_samples=700, block_bytes=TINY_BLOCK)
    after = thin_recording(read_csv(path), 700)
    _assert_same(streamed, after)
    info = streamed.metadata[THINNED]
    assert info["rows"] == 3000 and info["kept"] == len(streamed) and 700 / 1.19 <= len(streamed) <= 700
    np.testing.assert_array_equal(np.diff(streamed.t_s) > 0, True)  # file order kept


def test_thinning_keeps_repeats_together_so_cleaning_still_finds_them(tmp_path):
    """A recording pasted in three times and a stuck sensor: the thinned recording shows both to clean()."""
    rec = simulate(4000, seed=1).recording
    stuck = rec.mag.copy()
    stuck[1000:1400] = stuck[1000]
    one = type(rec)(mag=stuck, units=rec.units, accel_mps2=rec.accel_mps2, gyro_rad_s=rec.gyro_rad_s)
    tripled = type(rec)(mag=np.tile(one.mag, (3, 1)), units=rec.units, accel_mps2=np.tile(one.accel_mps2, (3, 1)),
                        gyro_rad_s=np.tile(one.gyro_rad_s, (3, 1)))
    thin = thin_recording(tripled, 3000)
    assert len(thin) <= 3000
    cleaned = clean(thin)
    full = clean(tripled)
    # two thirds of the thinned rows are copies, as in the whole recording
    share_thin = cleaned.dropped["duplicate"] / len(thin)
    share_full = full.dropped["duplicate"] / len(tripled)
    assert share_thin == pytest.approx(share_full, abs=0.03)
    assert any("repeated the same reading 400 times" in note for note in cleaned.notes)  # even if dropped
    # same reading -> same key; the key does not depend on where the row is
    keys = thinning_keys(tripled.mag)
    np.testing.assert_array_equal(keys[:4000], keys[4000:8000])


def test_significant_matches_printf_to_the_last_digit():
    values = np.random.default_rng(2).normal(size=20000) * 10.0 ** np.random.default_rng(3).uniform(-8, 12, 20000)
    ours = significant(values, 9)
    theirs = np.array([float(f"{v:.9g}") if abs(v) < 1e5 else float(f"{v:.15g}") for v in values])
    digits = np.where(np.abs(values) < 1e5, 9, 15)
    unit = 10.0 ** (np.floor(np.log10(np.abs(values))) - digits + 1)
    assert np.all(np.abs(ours - theirs) <= unit * 1.5)  # one unit in the last digit: a tie, or 15 digits of a double
    assert np.mean(ours == theirs) > 0.97
    assert np.isnan(significant(np.array([np.nan]), 9)[0]) and significant(np.array([0.0]), 9)[0] == 0.0


_READ_PEAK = textwrap.dedent("""
    import sys
    import numpy as np
    from compasscal.io import read_recording
    from compasscal.io.csv_stream import CsvBlockWriter
    rows, path = int(sys.argv[1]), sys.argv[2]
    rng = np.random.default_rng(0)
    if sys.argv[3] != "write":
        rec = read_recording(path, units="uT", max_samples=int(sys.argv[3]) or None)
        assert len(rec) > 0
        # the peak of this process's own memory: VmHWM (ru_maxrss would keep the forking pytest's peak)
        status = open("/proc/self/status").read()
        print(int(status.split("VmHWM:")[1].split()[0]) >> 10)
        sys.exit(0)
    with open(path, "w", encoding="ascii", newline="") as handle:
        writer = CsvBlockWriter(handle, ["t", "mx", "my", "mz", "ax", "ay", "az"], precision=12)
        for start in range(0, rows, 200_000):
            n = min(200_000, rows - start)
            mag = rng.normal(size=(n, 3)) * 30
            acc = rng.normal(size=(n, 3)) + [0, 0, -9.8]
            writer.write({"t": (start + np.arange(n)) * 0.01, "mx": mag[:, 0], "my": mag[:, 1], "mz": mag[:, 2],
                          "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2]})
""")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the peak memory from /proc/self/status")
def test_reading_a_million_rows_stays_within_a_bounded_memory(tmp_path):
    """1e6 rows x 7 columns (~96 MB of text, 56 MB as float64): read in blocks the peak is the arrays plus a block
    or two, thinned it is flat. (The whole-file reader peaks at ~270 MiB here, but at ~3x the file's size: it
    holds the text.)"""
    peaks = {}
    subprocess.run([sys.executable, "-c", _READ_PEAK, "1000000", str(tmp_path / "big.csv"), "write"], check=True)
    for cap in (0, 100_000):
        done = subprocess.run([sys.executable, "-c", _READ_PEAK, "1000000", str(tmp_path / "big.csv"), str(cap)],
                              capture_output=True, text=True, check=True)
        peaks[cap] = int(done.stdout.split()[0])
    assert peaks[0] < 450, peaks  # MiB, generous: the interpreter, numpy, pyarrow and the arrays are ~250
    assert peaks[100_000] < 350, peaks


def test_longest_repeat_run_is_counted_across_blocks():
    from compasscal.io.csv_stream import _Repeats
    from compasscal.data.preprocess import longest_run

    rng = np.random.default_rng(0)
    for _ in range(200):
        mag = rng.integers(0, 3, size=(int(rng.integers(1, 60)), 3)).astype(float)
        mag[rng.random(len(mag)) < 0.5] = 1.0
        same = np.concatenate([[False], np.all(mag[1:] == mag[:-1], axis=1)])
        runs, cuts = _Repeats(), sorted(rng.integers(0, len(mag), 3))
        for a, b in zip([0, *cuts], [*cuts, len(mag)]):
            runs.add(mag[a:b])
        assert runs.longest == longest_run(same)


def test_a_magnetometer_column_with_no_number_is_named_when_streamed_too(tmp_path):
    # reviewer: files of 32 MiB or more are read block by block; an all-NaN magnetometer column must get read_csv's
    # one-line error there too, not "only 0 usable samples" later
    path = tmp_path / "nan_column.csv"
    rows = "\n".join(f"{i * 0.01:.2f},{20 + i % 7},nan,{-40 + i % 5}" for i in range(400))
    path.write_text("t,mx,my,mz\n" + rows + "\n")
    for read in (read_csv, lambda p, **kw: read_csv_streamed(p, block_bytes=TINY_BLOCK, **kw)):
        with pytest.raises(InputError, match="magnetometer column 'my' has no number in any"):
            read(path, units="uT")
