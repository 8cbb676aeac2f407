"""The simulated car drive is physically consistent: its signals follow from one trajectory (compasscal.simulation
.driving), so the tests of the level frame can trust it."""

from __future__ import annotations

import math

import numpy as np

from compasscal.core.units import STANDARD_GRAVITY_MPS2
from compasscal.simulation.driving import ACCEL_NOISE_MPS2, GYRO_NOISE_RAD_S, MAG_NOISE_UT, simulate_drive


def test_standing_reads_gravity_and_the_gyro_bias():
    sim = simulate_drive(seed=0)
    rec, rest = sim.recording, sim.parts["standing"]
    n = int(rest.sum())
    f = rec.accel_mps2[rest].mean(axis=0)
    down_true = sim.R_sensor_to_ned[rest][:, 2, :].mean(axis=0)
    # at rest the specific force is -g along the true down, to the accelerometer noise over n samples
    assert np.linalg.norm(f + STANDARD_GRAVITY_MPS2 * down_true) < 5 * ACCEL_NOISE_MPS2 / math.sqrt(n) * math.sqrt(3)
    assert np.linalg.norm(rec.gyro_rad_s[rest].mean(axis=0) - sim.info["gyro_bias_rad_s"]) \
        < 5 * GYRO_NOISE_RAD_S / math.sqrt(n) * math.sqrt(3)


def test_circles_feel_the_centripetal_acceleration_and_the_truth_calibrates():
    sim = simulate_drive(seed=1, lot_slope_deg=0.0, roll_deg_per_mps2=0.0, pitch_deg_per_mps2=0.0)
    rows = sim.parts["circles"]
    # steady circling at 5 m/s on a 12 m circle: v^2 / r = 2.08 m/s^2 of horizontal specific force
    f_ned = np.einsum("nij,nj->ni", sim.R_sensor_to_ned[rows], sim.recording.accel_mps2[rows])
    horizontal = np.median(np.linalg.norm(f_ned[:, :2], axis=1))
    assert abs(horizontal - 5.0 ** 2 / 12.0) < 0.1
    # the true calibration maps every reading to |B| within the magnetometer noise, and heading within its floor
    c = (sim.recording.mag - sim.offset_uT) @ sim.matrix.T
    assert np.std(np.linalg.norm(c, axis=1) - np.linalg.norm(sim.field_ned_uT)) < 2 * MAG_NOISE_UT
    h = math.hypot(*sim.field_ned_uT[:2])
    assert sim.heading_rms_deg(sim.offset_uT, sim.matrix) < 3 * math.degrees(MAG_NOISE_UT / h)


def test_the_lot_is_a_plane_and_the_body_rolls_outward():
    # no suspension: on the sloped lot the car's down axis is the lot's normal, fixed in NED, at every heading
    sim = simulate_drive(seed=2, lot_slope_deg=3.0, roll_deg_per_mps2=0.0, pitch_deg_per_mps2=0.0)
    down = sim.R_sensor_to_ned[sim.parts["circles"]][:, :, 2]
    assert np.degrees(np.max(np.linalg.norm(down - down.mean(axis=0), axis=1))) < 0.01
    assert abs(math.degrees(math.acos(down.mean(axis=0)[2])) - 3.0) < 0.01
    # with it: a right turn (yaw rate > 0) rolls the car to the left (outward), a left turn to the right
    flat = dict(lot_slope_deg=0.0, pitch_deg_per_mps2=0.0)
    sim = simulate_drive(seed=2, roll_deg_per_mps2=1.0, **flat)
    R, w = sim.R_sensor_to_ned, sim.recording.gyro_rad_s
    roll = np.degrees(np.arctan2(R[:, 2, 1], R[:, 2, 2]))
    right = sim.parts["circles"] & (w[:, 2] > 0.3)
    left = sim.parts["circles"] & (w[:, 2] < -0.3)
    # steady circling: 2.08 m/s^2 of lateral acceleration, 1 deg per m/s^2
    assert abs(np.median(roll[right]) + 5.0 ** 2 / 12.0) < 0.1 and abs(np.median(roll[left]) - 5.0 ** 2 / 12.0) < 0.1
