"""The level frame of a driving car (issue 20): the gyro's rotation axis (bias removed) against the accelerometer's
"quasi-static" samples, on simulated drives with known truth (compasscal.simulation.driving): a lot sloped 2 deg,
body roll 0.5 deg and pitch 0.3 deg per m/s^2, a 3 mrad/s gyro bias, the car braking and speeding up in a line."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from compasscal.core.errors import FitRefused
from compasscal.estimators import gravity
from compasscal.geometry.attitude import tilt_deg_about
from compasscal.geometry.rotations import rot_x
from compasscal.simulation.driving import DRIVE_RATE_HZ, DRIVE_SITE, simulate_drive
from compasscal.simulation.sensor import body_rate
from compasscal.vehicle import methods, steps

SITE = methods.Site(DRIVE_SITE["lat"], DRIVE_SITE["lon"], DRIVE_SITE["alt_km"], DRIVE_SITE["date"])


def true_axis(sim) -> np.ndarray:
    """The noise-free rotation axis of the circles in sensor axes (down), from the true attitude."""
    rows = sim.parts["circles"]
    w = body_rate(sim.R_sensor_to_ned, 1.0 / DRIVE_RATE_HZ)[rows]
    down = sim.R_sensor_to_ned[rows][:, 2, :].mean(axis=0)
    rate = w @ down
    turning = np.abs(rate) > gravity.GYRO_FRAME_MIN_RATE_RAD_S
    a = (w[turning] * np.sign(rate[turning])[:, None]).sum(axis=0)
    return a / np.linalg.norm(a)


def turn_of(sim):
    return steps.prepare("turn", sim.select("standing", "circles"))


@pytest.mark.parametrize("seed, mount", [(0, (0.0, 0.0, 0.0)), (1, (3.0, 60.0, -5.0))])
def test_turn_only_fits_in_the_rotation_axis_frame(seed, mount):
    sim = simulate_drive(seed=seed, mount_deg=mount)
    r = methods.turn_only(turn_of(sim), SITE)
    info = r.quality["gravity_info"]
    assert info["level_frame_source"] == "gyro rotation axis" and info["gyro_bias_estimated"]
    std_deg = info["level_frame_std_deg"]
    frame_err = float(tilt_deg_about(r.quality["level_frame_down"][None, :], true_axis(sim))[0])
    # stated frame uncertainty: at least GYRO_FRAME_MIN_STD_RAD (0.2 deg); the error is within 3 sigma of it
    assert std_deg >= math.degrees(gravity.GYRO_FRAME_MIN_STD_RAD) and frame_err < 3 * std_deg, (frame_err, std_deg)
    # heading over the town drive, levelled with the true attitude: the noise floor of the true calibration plus
    # what a 3-sigma frame error leaks of the vertical field (Z / H ~ 2.6 at the site) and the WMM Z offset on a
    # 2 deg lot (H sin 2 deg along the lot's normal)
    floor = sim.heading_rms_deg(sim.offset_uT, sim.matrix)
    z_over_h = abs(sim.field_ned_uT[2]) / math.hypot(*sim.field_ned_uT[:2])
    got = sim.heading_rms_deg(r.offset, r.matrix)
    assert got < floor + z_over_h * 3 * math.degrees(gravity.GYRO_FRAME_MIN_STD_RAD), (got, floor)


def test_quasi_static_frame_is_tilted_by_braking_the_axis_is_not():
    """The car brakes and speeds up in a straight line (gyro still, |f| within 0.2 % of g): those samples pass the
    quasi-static test, and their mean is tilted; the rotation axis is not."""
    sim = simulate_drive(seed=0, lot_slope_deg=0.0, roll_deg_per_mps2=0.0, pitch_deg_per_mps2=0.0)
    turn = turn_of(sim)
    calm = gravity.turn_gravity(turn, "mean")
    axis = gravity.rotation_axis(turn, calm.frame[2])
    assert axis is not None
    truth = true_axis(sim)
    calm_err = float(tilt_deg_about(calm.frame[2][None, :], truth)[0])
    axis_err = float(tilt_deg_about(axis.down[None, :], truth)[0])
    assert calm_err > 0.5 and axis_err < 3 * math.degrees(axis.std_rad), (calm_err, axis_err, axis.std_rad)


@pytest.mark.parametrize("both", [True, False])
def test_gyro_bias_across_the_axis_is_removed(both):
    sim = simulate_drive(seed=2, gyro_bias_rad_s=0.01, both_directions=both)
    turn = turn_of(sim)
    axis = gravity.rotation_axis(turn, gravity.turn_gravity(turn, "mean").frame[2])
    assert axis is not None and axis.bias_removed
    b = np.asarray(sim.info["gyro_bias_rad_s"])
    b_perp = b - (b @ axis.down) * axis.down
    # a 10 mrad/s bias at 0.42 rad/s would tilt a plain mean axis by up to 1.4 deg; what is left is the gyro noise
    # (3 mrad/s per sample) and the roll/pitch rates of the turn's entry and exit, well under a mrad/s
    assert np.linalg.norm(axis.bias_rad_s - b_perp) < 1e-3, (axis.bias_rad_s, b_perp)
    assert float(tilt_deg_about(axis.down[None, :], true_axis(sim))[0]) < 3 * math.degrees(axis.std_rad)


def test_frame_disagreeing_with_the_readings_plane():
    """Axes of the accelerometer/gyro that are not the magnetometer's: the readings' plane tells."""
    sim = simulate_drive(seed=3, mount_deg=(3.0, 60.0, -5.0))
    rec = sim.select("standing", "circles")
    R = rot_x(np.array([math.radians(80.0)]))[0]
    # only the gyro turned: its axis is refused, the accelerometer's frame (which agrees) is used
    r = methods.turn_only(steps.prepare("turn", dataclasses.replace(rec, gyro_rad_s=rec.gyro_rad_s @ R.T)), SITE)
    assert any("gyro's axes are not the magnetometer's" in x for x in r.quality["gravity_reasons"])
    assert r.quality["gravity_info"]["readings_plane_offset_deg"] < gravity.READINGS_PLANE_AGREE_DEG
    # both turned: no frame agrees with the readings, a refusal that names the options
    both = dataclasses.replace(rec, gyro_rad_s=rec.gyro_rad_s @ R.T, accel_mps2=rec.accel_mps2 @ R.T)
    with pytest.raises(FitRefused, match="--accel-axes \\(the gyro follows it\\)"):
        methods.turn_only(steps.prepare("turn", both), SITE)


@pytest.mark.parametrize("seed, kw", [
    (4, {"mount_deg": (3.0, 60.0, -5.0)}),                                   # phone pitched 60 deg in a holder
    (5, {"mount_deg": (-2.0, 8.0, 30.0), "both_directions": False, "stand_s": 0.5}),   # vn100-like: one way, ~no rest
    (6, {"mount_deg": (4.0, -3.0, 0.0)}),
])
def test_level_frame_rule_on_simulated_truth(seed, kw):
    """Turn-only's level-frame rule (the gyro's rotation axis whenever one constant frame is used) is justified here,
    on simulated drives with a known tilted mount -- not on a real recording: the only real car (vn100) is a judging
    recording. The alternative rules are scored the same way by fitting turn-only in their frame (``level_frame``):
    the accelerometer's mean over the quasi-static, not-turning samples (the frame kept "at rest" before). Braking and
    speeding up in a line pass the stillness test and tilt that frame; the rotation axis is not tilted by them."""
    sim = simulate_drive(seed=seed, **kw)
    prep = turn_of(sim)
    auto = methods.turn_only(prep, SITE)
    assert auto.quality["gravity_info"]["level_frame_source"] == "gyro rotation axis"
    std = math.radians(auto.quality["gravity_info"]["level_frame_std_deg"])
    z_over_h = abs(sim.field_ned_uT[2]) / math.hypot(*sim.field_ned_uT[:2])
    truth = true_axis(sim)
    in_true = methods.turn_only(prep, SITE, level_frame=(truth, 0.0))
    assert in_true.quality["gravity_info"]["level_frame_source"] == "given"
    assert np.allclose(in_true.quality["level_frame_down"], truth)
    got = {"true": sim.heading_rms_deg(in_true.offset, in_true.matrix), "rule": sim.heading_rms_deg(auto.offset,
                                                                                                    auto.matrix)}
    accel = gravity.turn_gravity(prep, "mean")
    r = methods.turn_only(prep, SITE, level_frame=(accel.frame[2], accel.frame_std_rad))
    got["accelerometer at rest"] = sim.heading_rms_deg(r.offset, r.matrix)
    floor = sim.heading_rms_deg(sim.offset_uT, sim.matrix)
    # fitted in the true frame, turn-only is at the noise floor plus what the WMM Z offset costs on the 2 deg lot
    assert got["true"] < floor + z_over_h * math.degrees(gravity.GYRO_FRAME_MIN_STD_RAD), (got, floor)
    # the rule's frame costs at most what 3 sigma of its stated frame uncertainty leaks of the vertical field
    assert got["rule"] < got["true"] + z_over_h * 3 * math.degrees(std), (got, std)
    # and the accelerometer's frame, tilted by the braking, costs more than the rule's by more than that same 3 sigma
    frame_err = float(tilt_deg_about(accel.frame[2][None, :], truth)[0])
    assert frame_err > 3 * math.degrees(std), (frame_err, std)
    assert got["accelerometer at rest"] > got["rule"] + z_over_h * math.degrees(std), got


@pytest.mark.parametrize("both", [False, True], ids=["one-way", "both-ways"])
def test_body_roll_the_frame_of_the_steady_circling(both, monkeypatch):
    """A car rolling outward in its circles (1.5 deg per m/s^2, 2.1 m/s^2: a steady roll of 3 deg one way) on a
    flat lot. The readings of the steady circling lie about the gyro's rotation axis, so fitted there turn-only has the
    car's calibration, right for the straight town drive too (scored with the true attitude); the frame of the car at
    rest leaks Z x the roll (``benchmarks/bench_vehicle.py --only-roll``: 4.1 deg at 3 deg of roll against 0.28). What
    the axis is not the frame of are the samples at another roll (standing, the ramps into and out of the circles):
    fitted with every sample, one way 1.3 deg, both ways 0.6; the rule fits the steady-turning samples, each direction
    moved from its own axis into the common frame (``vehicle.turn_roll``)."""
    sim = simulate_drive(seed=7, lot_slope_deg=0.0, roll_deg_per_mps2=1.5, both_directions=both)
    prep = turn_of(sim)
    z_over_h = abs(sim.field_ned_uT[2]) / math.hypot(*sim.field_ned_uT[:2])
    floor = sim.heading_rms_deg(sim.offset_uT, sim.matrix)
    rule = methods.turn_only(prep, SITE)
    std = rule.quality["gravity_info"]["level_frame_std_deg"]
    assert rule.quality["samples_fitted"] < len(prep.recording) - 300
    assert any(s.startswith("turn-only body roll") for s in rule.steps)
    got = sim.heading_rms_deg(rule.offset, rule.matrix)
    # the rule: the noise floor plus at most what its stated frame 1-sigma leaks of the vertical field
    assert got < floor + z_over_h * std, (got, floor, std)
    rest = sim.R_sensor_to_ned[sim.parts["town"]][:, 2, :].mean(axis=0)
    rest /= np.linalg.norm(rest)
    roll = float(tilt_deg_about(rest[None, :], true_axis(sim))[0])
    at_rest = methods.turn_only(prep, SITE, level_frame=(rest, 0.0))
    monkeypatch.setattr("compasscal.vehicle.turn_only.steady_turn", lambda *a: None)
    every = methods.turn_only(prep, SITE)
    if not both:
        # one way: the steady roll is the frame at rest's error, and it leaks (a third of Z/H x roll at the least)
        assert roll > 2.5
        assert sim.heading_rms_deg(at_rest.offset, at_rest.matrix) > got + z_over_h * roll / 3.0, roll
    # every sample fitted: the off-circle samples' pull; one way beyond the frame's own 1-sigma leak (1.3 against
    # 0.28 + 0.45), both ways (0.61 against 0.28) beyond ten times the seed-to-seed spread of the noise floor (0.01)
    margin = z_over_h * std if not both else 0.1
    assert sim.heading_rms_deg(every.offset, every.matrix) > got + margin
