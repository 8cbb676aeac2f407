"""simulation.vehicle's turn on a slope is a plane: heading uphill pitches the nose up and the body's down axis stays
the plane's normal (the accelerometer, levelled by the heading alone, reads the slope as one constant vector)."""

from __future__ import annotations

import math

import numpy as np

from compasscal.core.units import STANDARD_GRAVITY_MPS2
from compasscal.simulation.vehicle import ACCEL_NOISE_MPS2, simulate_vehicle


def test_the_turns_slope_is_a_plane_rising_uphill():
    sim = simulate_vehicle(seed=4, tilt_deg=4.0)
    rec, truth = sim.recordings["turn"], sim.truth
    yaw = np.radians(rec.reference_heading_deg)
    f = rec.accel_mps2
    # the specific force at rest points up: its horizontal part (forward, right) turned by the heading into north
    # and east is g sin(slope) toward the uphill azimuth, constant for a plane (a nose-down uphill turned it at twice
    # the heading, averaging to zero); the bumps (9.1 and 13.7 cycles over the turn) and the noise average out
    n_e = np.column_stack([f[:, 0] * np.cos(yaw) - f[:, 1] * np.sin(yaw), f[:, 0] * np.sin(yaw) + f[:, 1] * np.cos(yaw)])
    mean = n_e.mean(axis=0)
    expected = STANDARD_GRAVITY_MPS2 * math.sin(math.radians(truth["turn_slope_deg"]))
    bumps = STANDARD_GRAVITY_MPS2 * math.radians(truth["tilt_deg"] / 2) / (2 * math.pi * 9.1)
    assert abs(np.linalg.norm(mean) - expected) < 2 * bumps + 5 * ACCEL_NOISE_MPS2 / math.sqrt(len(f))
    azimuth = math.degrees(math.atan2(mean[1], mean[0])) % 360.0
    assert abs((azimuth - truth["turn_uphill_deg"] + 180.0) % 360.0 - 180.0) < math.degrees(2 * bumps / expected) + 1
