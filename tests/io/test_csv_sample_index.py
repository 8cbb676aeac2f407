"""A time column that counts samples (ckexplorer's t: 0, 1, 2, ..., no unit; its README: "no timestamps") is read as
seconds (1 Hz) all the same, but recorded as a sample index, so that a refusal naming stretches of the file says
"samples 0-750", not "t 0-750 s" (a referee: a sample index labelled in seconds)."""

from __future__ import annotations

import numpy as np
import pytest

from _support.shared_data import shared_data
from compasscal.io import read_recording
from compasscal.io.csv import TIME_IS_SAMPLE_INDEX, TIME_UNIT
from compasscal.pipeline import segments


def _table(tmp_path, name: str, t: np.ndarray):
    path = tmp_path / "r.csv"
    rng = np.random.default_rng(5)
    mag = rng.normal(size=(t.size, 3)) * 30.0
    path.write_text(f"{name},mx,my,mz\n" + "".join(f"{a:g},{b:.4f},{c:.4f},{d:.4f}\n" for a, (b, c, d) in zip(t, mag)))
    return read_recording(path, units="uT")


@pytest.mark.filterwarnings("ignore")
def test_a_counting_time_column_is_recorded_as_a_sample_index(tmp_path):
    counted = _table(tmp_path, "t", np.arange(300.0))
    assert counted.metadata.get(TIME_UNIT) == TIME_IS_SAMPLE_INDEX
    np.testing.assert_array_equal(counted.t_s, np.arange(300.0))   # read as before: seconds, 1 Hz
    # a time: a unit in its name, or a spacing other than one whole step
    for name, t in (("t_s", np.arange(300.0)), ("t", 0.01 * np.arange(300)), ("t", 2.0 * np.arange(300)),
                    ("time_ms", np.arange(300.0))):
        assert TIME_UNIT not in _table(tmp_path, name, t).metadata, (name, t[:3])


@pytest.mark.filterwarnings("ignore")
def test_ckexplorer_s_t_is_a_sample_index_and_broad_s_is_a_time():
    ck = read_recording(shared_data("real/ckexplorer_acc_mag_log.csv"))
    assert ck.metadata.get(TIME_UNIT) == TIME_IS_SAMPLE_INDEX
    thinned = read_recording(shared_data("real/ckexplorer_acc_mag_log.csv"), max_samples=3000)
    assert thinned.metadata.get(TIME_UNIT) == TIME_IS_SAMPLE_INDEX   # the whole column's spacing, not the kept rows'
    broad = read_recording(shared_data("real/broad/broad_03_undisturbed_slow_rotation_C.csv"), units="uT")
    assert TIME_UNIT not in broad.metadata


def test_stretches_of_a_sample_indexed_file_are_said_in_samples():
    stretches = [{"start_s": 0.0, "end_s": 925.0, "departure_pct": -4.5}, {"start_s": 3900.0, "end_s": 4975.0,
                                                                           "departure_pct": 5.1}]
    t = np.arange(4976.0)
    labels = segments.labels({TIME_UNIT: TIME_IS_SAMPLE_INDEX, "format": "csv"})
    assert labels == {"source_format": "csv", "time_unit": TIME_IS_SAMPLE_INDEX}
    said = segments.stretches_text(stretches, labels["time_unit"])
    assert said == "samples 0-925 (|field| 4.5 % below), samples 3900-4975 (|field| 5.1 % above)"
    assert segments.keep_text(stretches, t, labels["time_unit"]) == "e.g. keep samples 925-3900, 60 % of the file"
    assert " s " not in said and "t 0-925" not in said
    # seconds as before
    assert segments.stretches_text(stretches[:1]) == "t 0-925 s (|field| 4.5 % below)"
    assert segments.keep_text(stretches, t) == "e.g. keep t 925-3900 s, 60 % of the file"


@pytest.mark.filterwarnings("ignore")
def test_calibrate_names_the_stretches_of_a_sample_indexed_file_in_samples(capsys, tmp_path):
    """Tuning recording broad_01 (benchmarks/real/manifest.toml) without its gyro, its t replaced by the row number:
    its rests are named and the cut said in samples (before: "t 0-2623 s ... keep t 2623-11175 s")."""
    from compasscal.cli.main import main
    rows = shared_data("real/broad/broad_01_undisturbed_slow_rotation_A.csv").read_text().splitlines()
    indexed = tmp_path / "indexed.csv"
    indexed.write_text("\n".join([",".join(rows[0].split(",")[:7])]
                                 + [",".join([str(i)] + r.split(",")[1:7]) for i, r in enumerate(rows[1:])]) + "\n")
    code = main(["calibrate", str(indexed), "--axes", "flu", "--units", "uT", "--max-heading-error", "3", "-q",
                 "-o", str(tmp_path / "c.json")])
    text = capsys.readouterr().err
    assert code == 3 and "Before any of that" in text, text
    assert "samples 0-" in text and "e.g. keep samples " in text and " s (|field|" not in text, text
