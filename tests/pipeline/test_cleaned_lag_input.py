"""What the cleaning drops decides nothing after it: the lag is measured and compensated on the cleaned rows (a
referee's file with every row twice gave another model, the lag not compensated; NaN rows were counted twice with a
gyro), and an inf cell is treated as a NaN one (no raw numpy warning). Simulated, a magnetometer one sample late."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from compasscal.data.axes import remap
from compasscal.data.preprocess import clean
from compasscal.pipeline import run_calibration
from compasscal.simulation import simulate

#: every this many rows carries a bad cell
EVERY = 50


@pytest.fixture(scope="module")
def late():
    """6000 samples at 100 Hz, hand-held rates, the magnetometer a whole sample late (compensated: it is ~100
    of its standard errors and a whole sample)."""
    rec = simulate(6000, motion="sphere", duration_s=60.0, seed=4).recording
    return replace(rec, mag=rec.mag[:-1], t_s=rec.t_s[1:], accel_mps2=rec.accel_mps2[1:],
                   gyro_rad_s=rec.gyro_rad_s[1:], reference_heading_deg=None)


@pytest.fixture(scope="module")
def original(late):
    return run_calibration(late).calibration


def _same_model(a, b) -> None:
    assert (a.model, a.frame) == (b.model, b.frame)
    # the same rows fitted the same way: equal to float precision, not within a tolerance
    np.testing.assert_allclose(a.offset, b.offset, rtol=0, atol=1e-12 * a.field_strength)
    np.testing.assert_allclose(a.matrix, b.matrix, rtol=0, atol=1e-12)
    assert a.field_strength == pytest.approx(b.field_strength, rel=1e-12)
    assert a.quality["mag_lag_s"] == pytest.approx(b.quality["mag_lag_s"], rel=1e-12)


def test_every_row_twice_gives_the_model_of_the_rows_once(late, original):
    twice = np.repeat(np.arange(len(late)), 2)
    doubled = replace(late.select(twice), source="twice")
    cal = run_calibration(doubled).calibration
    assert original.quality["mag_lag_s"] is not None   # compensated on the original ...
    _same_model(cal, original)                           # ... and so on the file with every row twice
    assert cal.quality["dropped"] == {"duplicate": len(late)}
    assert any(f"{len(late)} duplicated samples dropped" in w for w in cal.warnings)


@pytest.fixture(scope="module")
def with_nan(late):
    mag = late.mag.copy()
    mag[::EVERY, 0] = np.nan
    return replace(late, mag=mag)


def test_nan_rows_are_counted_once_with_a_gyro(late, with_nan):
    cal = run_calibration(with_nan).calibration
    bad = len(range(0, len(late), EVERY))
    assert cal.quality["mag_lag_s"] is not None   # resampled, and the resampling lost none of the NaN rows' neighbours
    assert cal.quality["dropped"] == {"nan_or_inf": bad}
    assert cal.quality["n_samples"] == len(late) - bad - 1   # the one resampled row beyond the end is not input's


def test_inf_is_treated_as_nan_without_a_numpy_warning(late, with_nan):
    """inf in the magnetometer (through an axis mapping) and in the accelerometer and gyro: the model of NaN there."""
    def bad_cells(value: float):
        mag, accel, gyro = late.mag.copy(), late.accel_mps2.copy(), late.gyro_rad_s.copy()
        mag[::EVERY, 0] = value
        accel[7::EVERY, 1] = value
        gyro[13::EVERY, 2] = -value
        return remap(replace(late, mag=mag, accel_mps2=accel, gyro_rad_s=gyro), "flu")

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with_inf = bad_cells(np.inf)
        assert np.isinf(with_inf.mag[::EVERY, 0]).all() and np.isfinite(with_inf.mag[::EVERY, 1:]).all()
        cal_inf = run_calibration(with_inf).calibration
    cal_nan = run_calibration(bad_cells(np.nan)).calibration
    _same_model(cal_inf, cal_nan)
    assert cal_inf.quality["dropped"] == cal_nan.quality["dropped"] == {"nan_or_inf": len(range(0, len(late), EVERY))}


@pytest.mark.parametrize("stamp", [np.nan, np.inf, -np.inf])
def test_a_row_without_a_finite_time_stamp_is_dropped_and_counted(late, stamp):
    t = late.t_s.copy()
    t[[100, 2000]] = stamp
    cleaned = clean(replace(late, t_s=t))
    assert cleaned.dropped == {"no_time": 2} and len(cleaned.recording) == len(late) - 2
    assert any("2 samples without a finite time stamp" in n for n in cleaned.notes)
    assert np.isfinite(cleaned.recording.t_s).all()


def test_a_time_stamp_of_inf_changes_nothing_but_its_row(late):
    """One t = inf made broad_01 accepted at 2.6 deg, the lag unmeasured, where the file without it is refused at
    5.51 (a reviewer): now the model of the recording without that row."""
    t = late.t_s.copy()
    t[2000] = np.inf
    keep = np.arange(len(late)) != 2000
    cal = run_calibration(replace(late, t_s=t)).calibration
    _same_model(cal, run_calibration(late.select(keep)).calibration)
    assert cal.quality["dropped"] == {"no_time": 1}


def _stamps_missing(late, missing: int):
    """``late`` with its last ``missing`` time stamps NaN (a recording timed only at its start)."""
    t = late.t_s.copy()
    t[len(late) - missing:] = np.nan
    return replace(late, t_s=t)


def test_a_partly_timed_recording_keeps_every_row_untimed(late):
    """Ten stamps, then none (a reviewer's broad_01 with t cleared after row 11 lost 14225 of 14235 rows and was
    refused): every row kept and calibrated as the recording without a t column, said once."""
    partly = _stamps_missing(late, len(late) - 10)
    cleaned = clean(partly)
    assert cleaned.recording.t_s is None and len(cleaned.recording) == len(late) and not cleaned.dropped
    said = [n for n in cleaned.notes if "no finite time stamp" in n]
    assert said == [f"{len(late) - 10} of {len(late)} readable samples have no finite time stamp (over 1%: not a stray bad "
                    "stamp): every sample is kept and the recording calibrated untimed, so the magnetometer's lag "
                    "behind the gyro is not measured"]
    cal, untimed = (run_calibration(r).calibration for r in (partly, replace(late, t_s=None)))
    assert cal.quality["mag_lag_s"] is None and untimed.quality["mag_lag_s"] is None
    assert cal.quality["n_samples"] == untimed.quality["n_samples"] == len(late)
    assert (cal.model, cal.frame) == (untimed.model, untimed.frame)
    np.testing.assert_allclose(cal.offset, untimed.offset, rtol=0, atol=1e-12 * cal.field_strength)
    np.testing.assert_allclose(cal.matrix, untimed.matrix, rtol=0, atol=1e-12)
    assert sum("no finite time stamp" in w for w in cal.warnings) == 1


def test_unstamped_rows_are_dropped_up_to_the_share_then_the_recording_is_untimed(late):
    """NO_TIME_DROP_SHARE (1 %) is the line: at most that share of rows without a stamp are dropped (stray bad
    stamps), one more and every row is kept untimed."""
    from compasscal.data.preprocess import NO_TIME_DROP_SHARE
    most = int(NO_TIME_DROP_SHARE * len(late))
    dropped = clean(_stamps_missing(late, most))
    assert dropped.dropped == {"no_time": most} and np.isfinite(dropped.recording.t_s).all()
    kept = clean(_stamps_missing(late, most + 1))
    assert not kept.dropped and kept.recording.t_s is None and len(kept.recording) == len(late)


def test_wholly_nan_rows_do_not_make_a_timed_recording_untimed(late):
    """Rows whose time stamp and reading are both NaN (3 %: every 33rd) are dropped as bad input and do not count as
    'unstamped' rows of a partly timed recording (final read, stop 39: they made a timed recording untimed, its lag
    unmeasured and its stated error 80x smaller)."""
    t, mag = late.t_s.copy(), late.mag.copy()
    t[::33], mag[::33] = np.nan, np.nan
    cleaned = clean(replace(late, t_s=t, mag=mag))
    assert cleaned.recording.t_s is not None and not [n for n in cleaned.notes if "no finite time stamp" in n]
    assert cleaned.dropped.get("nan_or_inf") == len(t[::33])
