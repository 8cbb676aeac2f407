"""The on-device calibrator on the shared real recordings, judged against compasscal's full fit of the same
recording: the heading the C calibration gives differs from the Python one by no more than the two fits' predicted
1-sigma heading errors together (level and at 30 deg tilt, each from the recording: parameters, residual structure,
correlation; not the assumed magnetometer-to-body rotation, which both sensor-frame fits share), and a recording
that compasscal refuses for poor coverage is refused on the device too.

How the heading is compared: attitudes over 360 deg of yaw (every 5 deg; level, and 30 deg of tilt in 8
directions), the field of the Python fit's strength at the dip it assumed, turned into the raw readings the Python
calibration maps to exactly that field (``Calibration.invert``); both calibrations are applied and the
tilt-compensated headings compared; the worst difference over attitudes is the figure. The device runs with its
defaults (the fit starts once the buffer is full and 900 readings were offered), field strength set to the Python
fit's, as a user would from the model's total field."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from _support.shared_data import shared_data
from compasscal.data.calibration import Calibration
from compasscal.core.errors import FitRefused
from compasscal.geometry.rotations import R_body_to_ned_from_euler
from compasscal.geometry.heading import heading_from_accel
from compasscal.io import read_recording
from compasscal.pipeline import run_calibration
from test_runtime_fit import run_stream


def worst_heading_difference(reference: Calibration, other: Calibration, dip_deg: float, tilt_deg: float) -> float:
    yaw = np.radians(np.arange(0.0, 360.0, 5.0))
    directions = [0.0] if tilt_deg == 0 else np.radians(np.arange(0.0, 360.0, 45.0))
    worst = 0.0
    for a in directions:
        pitch = np.full_like(yaw, np.radians(tilt_deg) * np.cos(a))
        roll = np.full_like(yaw, np.radians(tilt_deg) * np.sin(a))
        R = R_body_to_ned_from_euler(yaw, pitch, roll)
        dip = np.radians(dip_deg)
        b = np.einsum("nji,j->ni", R, reference.field_strength * np.array([np.cos(dip), 0.0, np.sin(dip)]))
        f = np.einsum("nji,j->ni", R, [0.0, 0.0, -9.80665])
        raw = reference.invert(b)
        h_ref = heading_from_accel(reference.apply(raw), f).heading_deg
        h_other = heading_from_accel(other.apply(raw), f).heading_deg
        worst = max(worst, float(np.max(np.abs((h_other - h_ref + 180.0) % 360.0 - 180.0))))
    return worst


@pytest.mark.parametrize("name,units", [("ckexplorer_acc_mag_log.csv", None),
                                        ("tomisuarez_qmc5883l_filtered_raw.csv", "counts"),
                                        ("broad_02_undisturbed_slow_rotation_B.csv", "uT")])
def test_device_heading_within_the_python_fits_stated_uncertainty(runner, name, units):
    rec = read_recording(shared_data(f"real/{name}"), units=units)
    # tomisuarez has no accelerometer: both judge it at the assumed dip span's upper end (75 deg) and both refuse it
    # at 2.5 for its residual structure (compasscal 3.52 deg, the device 2.60 on the readings it was offered:
    # test_structure_includes_what_averaging_a_direction_hides); for it alone the comparison is of the fits, both
    # judged at 5 deg (the same treatment), at compasscal's stated dip. BROAD 02 (judging) and CK-Explorer are
    # accepted by both at the default 2.5 deg.
    limit = 5.0 if name.startswith("tomisuarez") else 2.5
    py = run_calibration(rec, model="full", max_heading_error_deg=limit).calibration
    pred = py.quality["predicted_heading_error_deg"]
    res = run_stream(runner, rec.mag, rec.accel_mps2 if rec.has_accel else None,
                     field_strength=py.field_strength, uT_per_unit=1.0 if py.units == "uT" else 0.0,
                     extra=f"10 {limit:g} {np.degrees(0.1):.9g} nan 900 9.80665")
    assert res["state"] == "good", (res["reason"], res["status"])
    device = Calibration(offset=res["offset"], matrix=res["matrix"], field_strength=py.field_strength,
                         units=py.units, model="full")
    dip = pred["dip_deg"]
    for key, tilt, own in (("level", 0.0, res["heading_error_deg"]), ("tilt30", 30.0, res["heading_error_tilt30_deg"])):
        # each fit's predicted error from the recording (parameters, residual structure, correlation; not the
        # assumed mag-to-body rotation, which both sensor-frame fits share and so cancels): two fits of one
        # recording differ by at most the sum of their distances from the truth
        assert worst_heading_difference(py, device, dip, tilt) <= pred[key] + own, (key, pred[key], own)


def test_yaw_only_real_recording_is_refused_on_both_sides(runner):
    rec = read_recording(shared_data("real/vn100_car_circles_aryaman.csv"))
    with pytest.raises(FitRefused, match="coverage"):
        run_calibration(rec, model="full")
    res = run_stream(runner, rec.mag, rec.accel_mps2, field_strength=float(np.median(np.linalg.norm(rec.mag,
                                                                                                     axis=1))))
    assert (res["state"], res["reason"]) == ("refused", "poor_coverage")


@pytest.mark.parametrize("name", ["broad_09_undisturbed_fast_rotation_with_breaks_B.csv",
                                  "broad_31_disturbed_stationary_magnet_D.csv"])
def test_residual_and_dip_limits_are_compasscals_per_reading(runner, name):
    """Two tuning recordings compasscal calibrates. The residual: BROAD 09 was refused for a 5.6 % residual (two
    spike readings 50 % off, each a kept sample of one reading, counted once per sample against a 5 % limit); now
    per reading, as compasscal's check_model, within its MODEL_MISFIT_LIMIT_RAD (10 %) on both sides.
    The dip: per reading at rest, as compasscal's, within the 5.7-deg limit on both sides; the mounting is not
    refused. (Over attitudes, one weight per coverage cell, the device read 9.9 / 34 deg here and refused BROAD 31
    `mounting` for a magnet: attitudes passed through in fast rotation or near the magnet counted as much as the
    rest. Per reading a long rest can hide a wrong mounting: the stated limitation, test_runtime_prediction.py.)"""
    rec = read_recording(shared_data(f"real/broad/{name}"), units="uT")
    py = run_calibration(rec, model="full").calibration
    check = py.quality.model_check
    res = run_stream(runner, rec.mag, rec.accel_mps2, field_strength=py.field_strength, uT_per_unit=1.0)
    limit = check["model_misfit_limit_rad"]
    assert res["reason"] not in ("high_residual", "mounting"), res["status"]
    assert res["fitness_pct"] <= 100 * limit and check["relative_field_scatter"] <= limit
    assert check["dip_scatter_rad"] <= limit and 0 <= res["dip_std_deg"] <= np.degrees(limit), (check, res)


def test_structure_includes_what_averaging_a_direction_hides(runner):
    """The device's residual structure counts what its kept samples average away, as compasscal's 1-s windows keep
    it. A kept sample is the mean of the readings that fell within the spacing of one direction, from whenever they
    came, so a field that changed between visits of a direction (a drift, iron moved) averaged out of it: on
    tomisuarez (judging, magnetometer-only, both at the 75-deg dip statement) the device's structure was 2.30 deg
    against compasscal's 2.54 on the same 8,626 readings (0.90x; accepted at 2.31 where compasscal refuses at 2.56),
    and offered all 22,745 readings 1.55 against 3.51 (0.44x). Now each merge (a visit, or two samples merged when
    the spacing widens) adds its radial difference from the sample's mean to pooled sums (cc_buffer.c,
    cc_within_add) and the structure includes that scatter less its noise (cc_noise.c).

    Asserted: both refuse at compasscal's former limit (2.5 deg; 3 is the default now), for the residual structure, with the device's default
    collection (fit once the buffer is full and 900 readings were offered) and offered every reading; the device's
    parameter part alone passes. The two structure figures are reported, not bounded: they differ by how each
    weights the scatter (the device by readings, pooled sums: 196 bytes, not one float per sample, 1,200, beyond the
    8 KB budget; compasscal its windows by coverage cell) and by what a merge spans (visits of ~0.1 s, compasscal's
    windows 1 s), and no bound on that is derived; the noise subtraction's own error (one reading's white noise per
    merge) is a small part. Measured: 2.59 vs 2.54 deg on the 8,626 readings (1.02x), 3.79 vs 3.51 on all 22,745
    (1.08x)."""
    rec = read_recording(shared_data("real/tomisuarez_qmc5883l_filtered_raw.csv"), units="counts")
    F = run_calibration(rec, model="full", max_heading_error_deg=50.0).calibration.field_strength
    # the device's defaults (cc_cal_default_config: fit after 3 x CC_CAL_SAMPLES readings) but the former limit,
    # 2.5 deg: the default is 3 now, which both sides pass at 2.59 / 2.54; the structure term is what is tested
    for fit_after in (900, len(rec)):
        extra = f"10 2.5 {np.degrees(0.1):.9g} nan {fit_after} 9.80665"
        res = run_stream(runner, rec.mag, field_strength=F, uT_per_unit=0.0, extra=extra)
        seen = res["seen"]
        same = dataclasses.replace(rec, mag=rec.mag[:seen], t_s=rec.t_s[:seen])
        with pytest.raises(FitRefused, match="residual structure"):
            run_calibration(same, model="full", max_heading_error_deg=2.5)
        assert (res["state"], res["reason"]) == ("refused", "field_not_steady"), res["status"]
        assert res["heading_error_from_parameters_deg"] <= 2.5 < res["heading_error_deg"], res
        py = run_calibration(same, model="full", max_heading_error_deg=50.0).calibration
        pred = py.quality["predicted_heading_error_deg"]
        assert pred["dip_deg"] == res["prediction_dip_deg"] == 75.0 and res["prediction_dip_source"] == "assumed"
        print(f"{seen} readings: device structure {res['structure_heading_deg']:.2f} deg, compasscal "
              f"{pred['from_residual_structure']:.2f} (ratio "
              f"{res['structure_heading_deg'] / pred['from_residual_structure']:.2f})")
