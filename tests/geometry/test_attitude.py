"""Angles of an attitude: wrapping, pitch/roll and tilt from specific force, down vectors."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.geometry import attitude as A
from compasscal.geometry.rotations import R_body_to_ned_from_euler

G = 9.80665


def test_pitch_roll_from_specific_force_recover_the_attitude(rng):
    yaw, pitch, roll = rng.uniform(-3, 3, 300), rng.uniform(-1.4, 1.4, 300), rng.uniform(-3.1, 3.1, 300)
    R = R_body_to_ned_from_euler(yaw, pitch, roll)
    f = np.einsum("nji,j->ni", R, [0.0, 0.0, -G])  # f = R^T (0, 0, -g)
    p, r = A.pitch_roll_from_accel(f)
    np.testing.assert_allclose(p, np.degrees(pitch), atol=1e-9)
    np.testing.assert_allclose(A.wrap180(r - np.degrees(roll)), 0.0, atol=1e-9)
    tilt = A.tilt_from_pitch_roll_deg(p, r)
    down, ok = A.down_from_specific_force(f)
    assert ok.all()
    np.testing.assert_allclose(A.tilt_deg_about(down), tilt, atol=1e-7)


def test_wrap_and_masks():
    assert A.wrap360(-1e-17) == 0.0 and A.wrap360(360.0) == 0.0 and A.wrap180(190.0) == -170.0
    down, ok = A.down_from_specific_force(np.array([[0.0, 0.0, -9.8], [0, 0, 0], [np.nan, 0, 1]]))
    assert ok.tolist() == [True, False, False] and np.all(down[~ok] == 0)
    np.testing.assert_allclose(down[0], [0, 0, 1])


def test_level_frame_and_robust_spread():
    frame = A.level_frame_from_down(np.array([0.1, 0.0, 1.0]))
    np.testing.assert_allclose(frame @ frame.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(frame[2], np.array([0.1, 0, 1]) / np.hypot(0.1, 1))
    assert A.level_frame_from_down(np.array([0.0, 0.0, 2.0])) == pytest.approx(np.eye(3))
    rng = np.random.default_rng(1)
    spread = A.robust_relative_spread(9.8 * (1 + 0.01 * rng.normal(size=20000)))
    assert spread == pytest.approx(0.01, rel=0.05)  # MAD-based sigma of a normal sample: ~1 % of 1/sqrt(N)
