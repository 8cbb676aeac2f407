"""Rotations, checked against scipy.spatial.transform.Rotation (the reference for every convention named)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.core.errors import InputError
from compasscal.geometry import rotations as R


def test_euler_zyx_is_scipy_intrinsic_ZYX_and_round_trips(rng):
    ypr = np.column_stack([rng.uniform(-np.pi, np.pi, 500), rng.uniform(-1.5, 1.5, 500),
                           rng.uniform(-np.pi, np.pi, 500)])
    M = R.R_body_to_ned_from_euler(ypr[:, 0], ypr[:, 1], ypr[:, 2])
    np.testing.assert_allclose(M, Rotation.from_euler("ZYX", ypr).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(R.euler_from_R(M), ypr, atol=1e-12)


def test_quaternion_scalar_first_matches_scipy_and_zero_is_nan(rng):
    q = rng.normal(size=(200, 4))
    M = R.matrix_from_quaternion_wxyz(q)
    np.testing.assert_allclose(M, Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix(), atol=1e-14)
    assert np.isnan(R.matrix_from_quaternion_wxyz(np.zeros(4))).all()
    rot = Rotation.from_quat(q[:, [1, 2, 3, 0]])
    np.testing.assert_allclose(R.as_rotation_matrix(rot), M, atol=1e-14)
    np.testing.assert_allclose(R.as_rotation_matrix(M), M)
    with pytest.raises(InputError, match="quaternions"):
        R.as_rotation_matrix(np.zeros((3, 2)))


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-6, 5e-3, 0.3, 3.0])
def test_rotation_vector_matches_scipy_at_every_size(rng, angle):
    axes = rng.normal(size=(50, 3))
    v = angle * axes / np.linalg.norm(axes, axis=1, keepdims=True)
    np.testing.assert_allclose(R.matrix_from_rotation_vector(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-15)


def test_rodrigues_coefficients_mixed_small_and_large():
    th = np.array([0.0, 1e-5, 0.009, 0.011, 1.0, 2.5])
    a, b = R.rodrigues_coefficients(th ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        exact_a = np.where(th > 0, np.sin(th) / th, 1.0)
        exact_b = np.where(th > 0, (1 - np.cos(th)) / th ** 2, 0.5)
    np.testing.assert_allclose(a, exact_a, rtol=1e-12)
    np.testing.assert_allclose(b[th > 1e-3], exact_b[th > 1e-3], rtol=1e-9)  # 1 - cos cancels below
    np.testing.assert_allclose(b[th <= 1e-3], 0.5, rtol=1e-5)


def test_polar_decomposition_and_its_angle(rng):
    rot = Rotation.from_rotvec([0.01, -0.02, 0.03]).as_matrix()
    a = rng.uniform(-0.05, 0.05, (3, 3))
    S = np.eye(3) + (a + a.T) / 2
    Q, P = R.polar_decomposition(rot @ S)
    np.testing.assert_allclose(Q, rot, atol=1e-12)
    np.testing.assert_allclose(P, S, atol=1e-12)
    assert R.polar_rotation_deg(rot @ S) == pytest.approx(np.degrees(np.linalg.norm([0.01, -0.02, 0.03])), rel=1e-9)
    assert R.polar_rotation_deg(S) == pytest.approx(0.0, abs=1e-6)


def test_random_and_small_rotations_are_rotations(rng):
    Ms = R.random_rotation(rng, 100)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", Ms, Ms), np.broadcast_to(np.eye(3), Ms.shape), atol=1e-12)
    assert np.allclose(np.linalg.det(Ms), 1.0)
    assert R.rotation_angle_deg(R.small_rotation(rng, 2.5)) == pytest.approx(2.5, rel=1e-9)
    np.testing.assert_allclose(R.skew([1.0, 2.0, 3.0]) @ [4.0, 5.0, 6.0], np.cross([1, 2, 3], [4, 5, 6]))


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.3, 2.0, 3.1, np.pi - 1e-9, np.pi])
def test_rotation_vector_from_matrix_is_scipys_as_rotvec(rng, angle):
    for _ in range(50):
        axis = rng.normal(size=3)
        v = angle * axis / np.linalg.norm(axis)
        M = Rotation.from_rotvec(v).as_matrix()
        got, ref = R.rotation_vector_from_matrix(M), Rotation.from_matrix(M).as_rotvec()
        if angle > np.pi - 1e-6:  # a rotation by ~pi about a and about -a is the same rotation
            ref = ref if got @ ref >= 0 else -ref
        np.testing.assert_allclose(got, ref, atol=1e-13)
        np.testing.assert_allclose(R.matrix_from_rotation_vector(got), M, atol=1e-13)
