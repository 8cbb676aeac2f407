"""Where ``heading`` takes its tilt from, and what it states the accelerometer's tilt costs where that is no tilt
(referee refd H1, H2, M2).

Known truth: a simulated drive (``simulation.driving``: the true attitude and calibration) and a simulated
multicopter whose specific force stays along its body z (the thrust) while it tilts, with the true attitude as the
logged one. Bounds follow from the geometry: a tilt error e moves a heading by at most e tan(dip) (+ e).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.data.quality_record import CalibrationQuality
from compasscal.data.recording import Recording
from compasscal.geometry.attitude import tilt_deg_about, wrap180
from compasscal.heading.table import compute_heading
from compasscal.heading.tilt_source import down_from_pitch_roll
from compasscal.simulation.driving import DRIVE_SITE, simulate_drive

SITE = {"lat_deg": DRIVE_SITE["lat"], "lon_deg": DRIVE_SITE["lon"], "alt_km": DRIVE_SITE["alt_km"],
        "date": DRIVE_SITE["date"]}
#: what a vehicle fit (turn-only) writes when it found per-sample tilt unreliable (estimators.gravity.turn_gravity)
VEHICLE_QUALITY = {"method_gravity_mode": "mean level frame",
                   "method_gravity_reasons": ["the lateral acceleration follows the yaw rate (correlation +0.99, "
                                              "~8 deg of apparent tilt: centripetal acceleration)"],
                   "predicted_heading_error_deg": {"level": 0.5, "tilt30": 0.8}}


def true_yaw_deg(R: np.ndarray) -> np.ndarray:
    """The heading of the body x axis projected on the horizontal, from R_body_to_ned."""
    return np.degrees(np.arctan2(R[:, 1, 0], R[:, 0, 0]))


def calibration(offset, matrix, quality) -> Calibration:
    return Calibration(offset=np.asarray(offset, float), matrix=np.asarray(matrix, float), field_strength=50.0,
                       units="uT", model="truth", frame="accelerometer",
                       quality=CalibrationQuality.from_dict(quality))


def rms(x) -> float:
    x = np.asarray(x)
    return float(np.sqrt(np.mean(x[np.isfinite(x)] ** 2)))


def errors(table, R) -> np.ndarray:
    return wrap180(table.heading_true_deg - true_yaw_deg(R))


@pytest.fixture(scope="module")
def drive():
    sim = simulate_drive(seed=0)
    return sim, calibration(sim.offset_uT, sim.matrix, VEHICLE_QUALITY)


def test_vehicle_calibration_defaults_to_the_mean_frame_and_says_so(drive):
    sim, cal = drive
    table = compute_heading(sim.recording, cal, tilt="auto", **SITE)
    assert table.tilt == "mean"
    assert any("--tilt mean, the default here" in n and "centripetal" in n for n in table.notes)
    # the mean frame misses the road's real tilt only: bounded by that tilt (about the applied frame) x tan(dip)
    down_true = sim.R_sensor_to_ned[:, 2, :]
    frame = down_from_pitch_roll(table.pitch_deg, table.roll_deg)
    miss = np.array([tilt_deg_about(down_true[i:i + 1], frame[i])[0] for i in range(0, len(table), 50)])
    dip = math.radians(abs(table.inclination_deg))
    bound = rms(miss) * (math.tan(dip) + 1.0) + 0.5    # + the magnetometer noise's share
    accel = compute_heading(sim.recording, cal, tilt="accel", **SITE)
    got, got_accel = rms(errors(table, sim.R_sensor_to_ned)), rms(errors(accel, sim.R_sensor_to_ned))
    assert got < bound and got < got_accel / 2, (got, bound, got_accel)


def test_explicit_accel_on_a_vehicle_states_the_tilt_it_costs(drive):
    """Before: stated 0.67 deg (the calibration's figure alone) where the accelerometer's tilt costs ~8.6 deg."""
    sim, cal = drive
    table = compute_heading(sim.recording, cal, tilt="accel", **SITE)
    actual = rms(errors(table, sim.R_sensor_to_ned))
    stated = table.heading_true_uncertainty_summary_deg
    assert table.tilt_heading_error_deg is not None and actual > 3.0
    # the stated 1-sigma is the measured cost (RSS the calibration's): the same size as the real error
    assert 0.5 * actual < stated < 2.0 * actual, (stated, actual)
    assert any(w.startswith("--tilt accel:") and "mean level frame" in w for w in table.warnings)


def test_the_dip_check_uses_the_tilt_applied():
    """A perfect drive (flat lot, no grade, no body roll, true calibration): with one level frame applied the dip
    is the model's to the noise; before, the per-sample accelerometer's dip flagged ~20 % as disturbed."""
    sim = simulate_drive(seed=1, lot_slope_deg=0.0, town_grade_deg=0.0, roll_deg_per_mps2=0.0,
                         pitch_deg_per_mps2=0.0)
    cal = calibration(sim.offset_uT, sim.matrix, VEHICLE_QUALITY)
    table = compute_heading(sim.recording, cal, tilt="mean", **SITE)
    by_dip = np.abs(table.dip_error_deg) > table.thresholds["dip_tolerance_deg"]
    assert float(np.mean(by_dip)) < 0.01, float(np.mean(by_dip))


def flight(n: int = 3000, seed: int = 4):
    """A multicopter flying circles tilted 8-15 deg: its specific force stays along the body's -z (thrust), so the
    accelerometer reads level; the magnetometer reads the NED field in body axes (true calibration, 0.05 uT noise)."""
    from compasscal.geomag import field as geomag_field
    from compasscal.geometry.quaternions import QuaternionRotations

    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.04
    yaw = np.radians(np.cumsum(np.full(n, 0.04 * 12.0)) + 30.0)
    pitch = np.radians(11.5 + 3.5 * np.sin(2 * np.pi * t / 17.0))
    roll = np.radians(6.0 * np.sin(2 * np.pi * t / 11.0))
    R = QuaternionRotations.from_euler("ZYX", np.column_stack([yaw, pitch, roll])).as_matrix()
    g = geomag_field(SITE["lat_deg"], SITE["lon_deg"], SITE["alt_km"], SITE["date"])
    B = np.array([float(g.north_nT), float(g.east_nT), float(g.down_nT)]) / 1000.0
    mag = np.einsum("nji,j->ni", R, B) + rng.normal(scale=0.05, size=(n, 3))
    tilt = np.arccos(np.clip(R[:, 2, 2], -1, 1))
    accel = np.column_stack([np.zeros(n), np.zeros(n), -9.80665 / np.cos(tilt)]) + rng.normal(scale=0.05, size=(n, 3))
    rec = Recording(mag=mag, units="uT", t_s=t, accel_mps2=accel, source="simulated flight")
    return rec, R


def test_logged_attitude_is_the_default_tilt_and_accel_states_its_cost():
    rec, R = flight()
    cal = calibration(np.zeros(3), np.eye(3), {"predicted_heading_error_deg": {"level": 0.3, "tilt30": 0.5}})
    down = R[:, 2, :]                                   # R_body_to_ned^T (0, 0, 1): the logged attitude's down
    truth = true_yaw_deg(R)
    auto = compute_heading(rec, cal, tilt="auto", attitude_down=down, **SITE)
    assert auto.tilt == "attitude" and any("--tilt attitude, the default" in n for n in auto.notes)
    # noise only: 0.05 uT over a ~20 uT horizontal field is ~0.15 deg; 3 sigma and some
    assert rms(wrap180(auto.heading_true_deg - truth)) < 0.5
    accel = compute_heading(rec, cal, tilt="accel", attitude_down=down, **SITE)
    actual = rms(wrap180(accel.heading_true_deg - truth))
    assert actual > 5.0                                 # the accelerometer reads level at 8-15 deg of pitch
    assert accel.tilt_heading_error_deg == pytest.approx(actual, rel=0.1)
    assert accel.unreliable_fraction > 0.9              # every sample tilts more than 2 deg off the attitude's
    assert any("in flight the accelerometer does not measure tilt" in w for w in accel.warnings)


def test_an_attitude_is_not_slerped_across_a_logging_gap():
    """A sample inside a gap between logged attitudes longer than ATTITUDE_MAX_GAP_S gets no attitude (NaN: the
    tilt is unknown there), even within that limit of the gap's end (reviewer rev4: a sample 1 s into a 20-s gap
    was slerped between attitudes 20 s apart, 24 deg RMS of heading, unflagged); inside short intervals it is
    interpolated."""
    from compasscal.geometry.quaternions import QuaternionRotations
    from compasscal.heading.tilt_source import ATTITUDE_MAX_GAP_S, attitude_down
    from compasscal.io.log import Attitude

    t = np.concatenate([np.arange(0.0, 10.0, 0.1), np.arange(30.0, 40.0, 0.1)])    # 20 s without attitude
    pitch = np.radians(np.where(t < 20, 10.0, -30.0))
    q = np.column_stack([np.cos(pitch / 2), np.zeros_like(t), np.sin(pitch / 2), np.zeros_like(t)])
    att = Attitude(t_s=t, R_body_to_ned=QuaternionRotations(q), source="test")
    samples = np.array([5.05, 10.0 + 0.5 * ATTITUDE_MAX_GAP_S, 29.9, 30.0, 35.05])
    down = attitude_down(att, samples)
    assert np.isnan(down[1:3]).all()                        # inside the gap, near either end: unknown
    assert np.isfinite(down[[0, 3, 4]]).all()
    assert np.degrees(np.arcsin(-down[0, 0])) == pytest.approx(10.0, abs=1e-6)   # pitch 10 deg nose up
    assert np.degrees(np.arcsin(-down[3, 0])) == pytest.approx(-30.0, abs=1e-6)
