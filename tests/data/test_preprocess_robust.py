"""Corrupted cells, glitches, pasted-in repeats and time columns in the wrong unit are found before the fit."""

import warnings

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.io import read_csv, write_table
from compasscal.data.preprocess import DUPLICATE_BLOCK, MAX_READING, clean
from compasscal.data.recording import Recording
from compasscal.simulation import scenario


@pytest.fixture(scope="module")
def paper():
    return scenario("paper", n=1500, seed=7).recording  # raw counts, with accel, gyro and time


def copy(rec, **changes):
    fields = {"mag": rec.mag.copy(), "units": rec.units, "t_s": rec.t_s, "accel_mps2": rec.accel_mps2,
              "gyro_rad_s": rec.gyro_rad_s}
    fields.update(changes)
    return Recording(**fields)


@pytest.mark.parametrize("value", [1e11, 1e12, 1e20, 1e26, 1e100, -1e15])
def test_one_bad_cell_is_dropped_and_counted(paper, value):
    mag = paper.mag.copy()
    mag[321, 1] = value
    out = clean(copy(paper, mag=mag))
    kind = "implausible" if abs(value) >= MAX_READING else "outlier"
    assert out.dropped == {kind: 1} and len(out.recording) == len(paper) - 1
    assert any(("corrupted" if kind == "implausible" else "outlier") in n for n in out.notes)


def test_real_spread_is_not_an_outlier(paper):
    assert clean(paper).dropped == {}


def test_pasted_in_repeats_are_duplicates_with_and_without_time(paper):
    n = len(paper)
    tiled = {k: (np.tile(v, (5, 1)) if v.ndim == 2 else np.tile(v, 5)) for k, v in
             {"mag": paper.mag, "t_s": paper.t_s, "accel_mps2": paper.accel_mps2,
              "gyro_rad_s": paper.gyro_rad_s}.items()}
    with_time = clean(Recording(units="counts", **tiled))
    assert with_time.dropped == {"duplicate": 4 * n}
    without = clean(Recording(units="counts", **{**tiled, "t_s": None}))
    assert without.dropped == {"duplicate": 4 * n}
    np.testing.assert_array_equal(without.recording.mag, paper.mag)


def test_short_coincidences_in_quantised_data_are_kept(rng):
    mag = np.round(rng.normal(size=(3000, 3)) * 2) + [300, -200, 400]  # static, quantised: many equal rows
    assert "duplicate" not in clean(Recording(mag=mag, units="counts")).dropped
    assert DUPLICATE_BLOCK >= 10


def test_time_going_backwards_without_repeats_is_noted_not_dropped(paper):
    t = paper.t_s.copy()
    t[len(t) // 2:] -= t[len(t) // 2]  # two recordings joined, each starting at zero
    out = clean(copy(paper, t_s=t))
    assert "duplicate" not in out.dropped and any("backwards" in n for n in out.notes)


def test_cli_one_bad_cell_is_not_confident_nonsense(paper, tmp_path, capsys):
    path = tmp_path / "rec.csv"
    mag = paper.mag.copy()
    mag[100, 0] = 3e13
    write_table(path, {"t": paper.t_s, "mx_counts": mag[:, 0], "my_counts": mag[:, 1], "mz_counts": mag[:, 2],
                       "ax": paper.accel_mps2[:, 0], "ay": paper.accel_mps2[:, 1], "az": paper.accel_mps2[:, 2]})
    assert main(["calibrate", str(path), "-o", str(tmp_path / "cal.json")]) == 0
    assert "1 implausible" in capsys.readouterr().out


def test_constant_time_column_is_ignored_with_a_warning(paper, tmp_path):
    path = tmp_path / "const.csv"
    write_table(path, {"t": np.full(len(paper), 5.0), "mx": paper.mag[:, 0], "my": paper.mag[:, 1],
                       "mz": paper.mag[:, 2]})
    with pytest.warns(UserWarning, match="constant"):
        rec = read_csv(path)
    assert rec.t_s is None
    report = tmp_path / "report"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["calibrate", str(path), "-o", str(tmp_path / "c.json"), "--report", str(report)]) == 0


@pytest.mark.parametrize("header,factor,unit", [("timestamp", 1e6, "microseconds"), ("t", 1e3, "milliseconds"),
                                                ("time", 1e9, "nanoseconds")])
def test_time_unit_inferred_from_spacing(paper, tmp_path, header, factor, unit):
    path = tmp_path / "t.csv"
    write_table(path, {header: np.round(paper.t_s * factor), "mx": paper.mag[:, 0], "my": paper.mag[:, 1],
                       "mz": paper.mag[:, 2]})
    with pytest.warns(UserWarning, match=unit):
        rec = read_csv(path)
    np.testing.assert_allclose(rec.t_s, paper.t_s, atol=1.0 / factor)


def test_seconds_named_in_the_header_are_never_reinterpreted(paper, tmp_path):
    path = tmp_path / "t.csv"
    write_table(path, {"t_s": paper.t_s * 1e6, "mx": paper.mag[:, 0], "my": paper.mag[:, 1], "mz": paper.mag[:, 2]})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = read_csv(path)
    np.testing.assert_allclose(rec.t_s, paper.t_s * 1e6)


def test_an_unchanged_reading_with_a_new_time_stamp_is_a_new_sample(paper):
    # a quantised sensor at rest reads the same value at successive time stamps: each is a real sample
    mag = paper.mag.copy()
    mag[200:230] = mag[200]
    timed = clean(copy(paper, mag=mag))
    assert "repeated" not in timed.dropped and len(timed.recording) == len(paper)
    assert any("stuck" in n for n in timed.notes)  # a long run is still named
    # without time stamps nothing tells them apart: the repeats are dropped as before
    untimed = clean(copy(paper, mag=mag, t_s=None))
    assert untimed.dropped == {"repeated": 29}
    # a DataFlash log stamps the logging loop, which writes the latest (possibly stale) reading again
    logged = clean(Recording(mag=mag, units="counts", t_s=paper.t_s, metadata={"format": "dataflash"}))
    assert logged.dropped == {"repeated": 29}


def test_exact_repeats_of_time_and_reading_are_duplicates(paper):
    keep = np.arange(len(paper))
    again = np.sort(np.concatenate([keep, keep[100:140]]))  # rows 100-139 logged twice, in place
    rec = copy(paper, mag=paper.mag[again], t_s=paper.t_s[again], accel_mps2=paper.accel_mps2[again],
               gyro_rad_s=paper.gyro_rad_s[again])
    out = clean(rec)
    assert out.dropped == {"duplicate": 40}
    np.testing.assert_array_equal(out.recording.t_s, paper.t_s)


def test_a_recording_pasted_in_again_with_new_time_stamps_is_a_duplicate(paper):
    n = len(paper)
    dt = float(np.median(np.diff(paper.t_s)))
    t = np.concatenate([paper.t_s + k * (paper.t_s[-1] - paper.t_s[0] + dt) for k in range(5)])  # time goes on
    tile = {"mag": np.tile(paper.mag, (5, 1)), "accel_mps2": np.tile(paper.accel_mps2, (5, 1)),
            "gyro_rad_s": np.tile(paper.gyro_rad_s, (5, 1))}
    out = clean(Recording(units="counts", t_s=t, **tile))
    assert out.dropped == {"duplicate": 4 * n}


def test_repeating_a_recording_5x_does_not_shrink_the_predicted_error(paper):
    from compasscal import run_calibration

    once = run_calibration(paper).calibration.quality["predicted_heading_error_deg"]
    tiled = {k: (np.tile(v, (5, 1)) if v.ndim == 2 else np.tile(v, 5)) for k, v in
             {"mag": paper.mag, "t_s": paper.t_s, "accel_mps2": paper.accel_mps2,
              "gyro_rad_s": paper.gyro_rad_s}.items()}
    five = run_calibration(Recording(units="counts", **tiled)).calibration.quality["predicted_heading_error_deg"]
    assert five["tilt30"] == pytest.approx(once["tilt30"], rel=1e-6)
