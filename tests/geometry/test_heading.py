"""Tilt-compensated heading: eqs. (1)-(4) with the paper's misprints corrected, flags, recordings and the model."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.geometry.heading import (
    heading_from_accel, heading_from_rotation, level_from_body_matrix, level_heading,
    measured_dip_deg, pitch_roll_from_accel, tilt_compensated_heading, true_heading, wrap180, wrap360,
)
from compasscal.simulation import field_ned
from compasscal.geometry.rotations import R_body_to_ned_from_euler, rot_x, rot_y

G = 9.80665


def _attitudes(n=20000, seed=3, max_pitch_deg=85.0):
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(0.0, 360.0, n)
    pitch = rng.uniform(-max_pitch_deg, max_pitch_deg, n)
    roll = rng.uniform(-180.0, 180.0, n)
    # include the edges and the quadrant boundaries exactly
    yaw[:8] = [0, 90, 180, 270, 359.999999, 45, 135, 225]
    pitch[:8] = [max_pitch_deg, -max_pitch_deg, 0, 0, 0, 30, -30, 60]
    roll[:8] = [180, -180, 90, -90, 0, 179.9, -179.9, 0]
    R = R_body_to_ned_from_euler(np.radians(yaw), np.radians(pitch), np.radians(roll))
    return yaw, pitch, roll, R


def _body(R, vec_ned):
    return np.einsum("nji,j->ni", R, vec_ned)


# --------------------------------------------------------------------------------------------- exactness
def test_full_attitude_range_recovers_heading_noise_free():
    yaw, pitch, roll, R = _attitudes()
    b = _body(R, field_ned(50.0, 60.0))
    f = _body(R, np.array([0.0, 0.0, -G]))
    q_wxyz = Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]
    results = {
        "pitch/roll": tilt_compensated_heading(b, pitch, roll),
        "accel": heading_from_accel(b, f),
        "R": heading_from_rotation(b, R),
        "quaternion": heading_from_rotation(b, q_wxyz),
        "scipy": heading_from_rotation(b, Rotation.from_matrix(R)),
    }
    for name, res in results.items():
        err = np.abs(wrap180(res.heading_deg - yaw))
        assert err.max() < 1e-9, name
        assert np.all((res.heading_deg >= 0) & (res.heading_deg < 360)), name
        assert not res.unreliable.any(), name
    pitch_acc, roll_acc = pitch_roll_from_accel(f)
    assert np.abs(pitch_acc - pitch).max() < 1e-9
    assert np.abs(wrap180(roll_acc - roll)).max() < 1e-9


def test_southern_hemisphere_and_declination_field():
    yaw, pitch, roll, R = _attitudes(n=2000, seed=5)
    b = _body(R, field_ned(30.0, -65.0))  # negative dip: field points up
    res = heading_from_accel(b, _body(R, np.array([0.0, 0.0, -G])))
    assert np.abs(wrap180(res.heading_deg - yaw)).max() < 1e-9


def test_declination_east_positive_true_is_magnetic_plus_D():
    assert true_heading(10.0, -8.65) == pytest.approx(1.35)
    assert true_heading(355.0, 10.0) == pytest.approx(5.0)
    assert true_heading(5.0, -10.0) == pytest.approx(355.0)
    # a vehicle at true heading psi in a field whose north is D east of true north reads psi - D magnetic
    yaw, pitch, roll, R = _attitudes(n=500, seed=7)
    D = 12.5
    b = _body(R, field_ned(50.0, 55.0, declination_deg=D))
    magnetic = tilt_compensated_heading(b, pitch, roll).heading_deg
    assert np.abs(wrap180(magnetic - (yaw - D))).max() < 1e-9
    assert np.abs(wrap180(true_heading(magnetic, D) - yaw)).max() < 1e-9


def test_level_heading_eq1_cardinal_directions_clockwise():
    # FRD level: nose north -> field along +x; nose east -> magnetic north is on the left (-y)
    field = np.array([[1.0, 0.0, 0.8], [0.0, -1.0, 0.8], [-1.0, 0.0, 0.8], [0.0, 1.0, 0.8], [1.0, -1.0, 0.0]])
    np.testing.assert_allclose(level_heading(field), [0.0, 90.0, 180.0, 270.0, 45.0], atol=1e-12)


def test_wrap360_never_returns_360():
    assert wrap360(-1e-17) == 0.0
    assert wrap360(720.0) == 0.0
    assert wrap360(-90.0) == 270.0
    assert wrap180(190.0) == pytest.approx(-170.0)


# --------------------------------------------------------------------------------------------- paper errata
def _paper_eq3_as_printed(H, theta, phi):
    """Eq. (3) exactly as printed: arctan((Hx sin phi - Hy cos phi) / (Hx cos theta + Hy sin theta cos phi
    + Hz sin theta cos phi)). Misprints: Hx (is Hz) in the numerator, Hy sin(theta) cos(phi) (is sin(phi)),
    arctan of a ratio (is atan2)."""
    Hx, Hy, Hz = H[..., 0], H[..., 1], H[..., 2]
    num = Hx * np.sin(phi) - Hy * np.cos(phi)
    den = Hx * np.cos(theta) + Hy * np.sin(theta) * np.cos(phi) + Hz * np.sin(theta) * np.cos(phi)
    return np.degrees(np.arctan(num / den))


def _corrected_eq3(H, theta, phi):
    Hx, Hy, Hz = H[..., 0], H[..., 1], H[..., 2]
    num = Hz * np.sin(phi) - Hy * np.cos(phi)
    den = Hx * np.cos(theta) + Hy * np.sin(theta) * np.sin(phi) + Hz * np.sin(theta) * np.cos(phi)
    return wrap360(np.degrees(np.arctan2(num, den)))


def test_paper_eq3_misprints_are_not_reproduced():
    yaw, pitch, roll = 30.0, 20.0, 25.0      # first quadrant: arctan's quadrant loss is not the cause here
    R = R_body_to_ned_from_euler(np.radians([yaw]), np.radians([pitch]), np.radians([roll]))
    b = _body(R, field_ned(50.0, 60.0))
    th, ph = np.radians(pitch), np.radians(roll)
    printed = _paper_eq3_as_printed(b, th, ph)[0]
    ours = tilt_compensated_heading(b, pitch, roll).heading_deg[0]
    assert abs(wrap180(printed - yaw)) > 10.0        # the printed formula is wrong at this attitude
    assert abs(wrap180(ours - yaw)) < 1e-9           # ours is right
    assert abs(wrap180(_corrected_eq3(b, th, ph)[0] - yaw)) < 1e-9  # and is the corrected eq. (3) of the notes

    # each misprint alone breaks it: Hx for Hz in the numerator; cos(phi) for sin(phi) at Hy in the denominator
    Hx, Hy, Hz = b[0]
    only_numerator = np.degrees(np.arctan2(Hx * np.sin(ph) - Hy * np.cos(ph),
                                           Hx * np.cos(th) + Hy * np.sin(th) * np.sin(ph) + Hz * np.sin(th) * np.cos(ph)))
    only_denominator = np.degrees(np.arctan2(Hz * np.sin(ph) - Hy * np.cos(ph),
                                             Hx * np.cos(th) + Hy * np.sin(th) * np.cos(ph) + Hz * np.sin(th) * np.cos(ph)))
    assert abs(wrap180(only_numerator - yaw)) > 1.0
    assert abs(wrap180(only_denominator - yaw)) > 0.5

    # arctan of the ratio loses the quadrant even for a level compass: heading 200 deg comes out as 20 deg
    R = R_body_to_ned_from_euler(np.radians([200.0]), np.zeros(1), np.zeros(1))
    b = _body(R, field_ned(50.0, 60.0))
    assert _paper_eq3_as_printed(b, 0.0, 0.0)[0] == pytest.approx(20.0)
    assert tilt_compensated_heading(b, 0.0, 0.0).heading_deg[0] == pytest.approx(200.0)


def test_paper_eq2_element_22_misprint():
    theta, phi = np.radians(20.0), np.radians(35.0)
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    printed = np.array([[ct, sp * st, cp * st], [0.0, cp + sp * st, -sp], [-st, sp * ct, cp * ct]])
    ours = level_from_body_matrix(20.0, 35.0)
    np.testing.assert_allclose(ours, rot_y(theta) @ rot_x(phi), atol=1e-15)   # Ry(theta) Rx(phi)
    diff = np.abs(printed - ours)
    diff[1, 1] = 0.0
    assert diff.max() < 1e-15                        # only element (2,2) differs ...
    assert ours[1, 1] == pytest.approx(cp)           # ... which is cos(phi)
    assert abs(printed[1, 1] - cp) > 0.1
    np.testing.assert_allclose(ours @ ours.T, np.eye(3), atol=1e-15)
    assert not np.allclose(printed @ printed.T, np.eye(3), atol=1e-3)   # the printed one is not a rotation


# --------------------------------------------------------------------------------------------- flags
def test_near_pitch_90_is_flagged_not_crashed_or_nan():
    pitch = np.array([0.0, 85.0, 88.5, 89.9, 90.0, -90.0, -89.0])
    R = R_body_to_ned_from_euler(np.radians(np.full(7, 40.0)), np.radians(pitch), np.radians(np.full(7, 10.0)))
    b = _body(R, field_ned(50.0, 60.0))
    f = _body(R, np.array([0.0, 0.0, -G]))
    f[4] = [G, 0.0, 0.0]   # exactly nose up: fy = fz = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for res in (heading_from_accel(b, f), tilt_compensated_heading(b, pitch, 10.0), heading_from_rotation(b, R)):
            assert np.all(np.isfinite(res.heading_deg))
            np.testing.assert_array_equal(res.gimbal, [False, False, True, True, True, True, True])
            np.testing.assert_array_equal(res.unreliable, res.gimbal)


def test_bad_inputs_are_flagged():
    b = np.array([[20.0, 5.0, 40.0], [np.nan, 1.0, 1.0], [0.0, 0.0, 50.0], [0.0, 0.0, 0.0], [20.0, 5.0, 40.0]])
    f = np.array([[0, 0, -G], [0, 0, -G], [0, 0, -G], [0, 0, -G], [0.0, 0.0, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = heading_from_accel(b, f)
    # ok, NaN field, vertical field (no horizontal component), zero field, no gravity
    np.testing.assert_array_equal(res.unreliable, [False, True, True, True, True])
    res = heading_from_accel(b, f * 1.2, accel_tolerance_pct=5.0)   # accelerating: tilt not measurable
    assert res.unreliable.all()


def test_quaternion_zero_is_flagged():
    b = np.array([[20.0, 5.0, 40.0], [20.0, 5.0, 40.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = heading_from_rotation(b, np.array([[1.0, 0, 0, 0], [0.0, 0, 0, 0]]))
    np.testing.assert_array_equal(res.unreliable, [False, True])


def test_measured_dip_independent_of_attitude():
    _, _, _, R = _attitudes(n=1000, seed=11)
    for dip in (-70.0, 0.0, 30.0, 89.0):
        b = _body(R, field_ned(48.0, dip, 7.0))
        f = _body(R, np.array([0.0, 0.0, -G]))
        np.testing.assert_allclose(measured_dip_deg(b, f), dip, atol=1e-9)


# --------------------------------------------------------------------------------------------- recordings


