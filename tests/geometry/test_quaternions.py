"""geometry.quaternions against scipy.spatial.transform.Rotation, the API it stands in for (issue 23: `flight` on a
CSV no longer imports scipy.spatial). Where the formula is scipy's own the figures are the same to the bit; the
others (rotate, the eigenvector mean, Euler to quaternion) to rounding: 1e-12 at most, on unit quaternions."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.core.errors import InputError
from compasscal.flight.orientation import right_angle_rotations
from compasscal.geometry.quaternions import QuaternionRotations


@pytest.fixture
def quats(rng):
    """Quaternions of both signs and of norms 0.8-1.2 (normalised by both), scalar first."""
    return rng.normal(size=(4000, 4)) * rng.uniform(0.8, 1.2, (4000, 1))


def test_from_quat_as_quat_as_matrix_inv_magnitude_are_scipys_to_the_bit(quats):
    ours, scipys = QuaternionRotations.from_quat(quats, scalar_first=True), Rotation.from_quat(quats, scalar_first=True)
    assert np.array_equal(ours.as_quat(scalar_first=True), scipys.as_quat(scalar_first=True))
    assert np.array_equal(ours.as_quat(), scipys.as_quat())
    assert np.array_equal(ours.as_matrix(), scipys.as_matrix())
    assert np.array_equal(ours.inv().as_quat(), scipys.inv().as_quat())
    assert np.array_equal(ours.magnitude(), scipys.magnitude())
    last = quats[:, [1, 2, 3, 0]]      # scalar last, scipy's default
    assert np.array_equal(QuaternionRotations.from_quat(last).as_matrix(), Rotation.from_quat(last).as_matrix())
    assert len(ours) == len(scipys) and np.array_equal(ours[5:9].as_matrix(), scipys[5:9].as_matrix())
    other = QuaternionRotations.from_quat(quats[::-1], scalar_first=True)
    composed = (ours * other).as_matrix()
    np.testing.assert_allclose(composed, (scipys * Rotation.from_quat(quats[::-1], scalar_first=True)).as_matrix(),
                               rtol=0, atol=1e-14)


def test_euler_zyx_is_scipys_to_the_bit_also_at_the_gimbal_lock(quats):
    ours, scipys = QuaternionRotations.from_quat(quats, scalar_first=True), Rotation.from_quat(quats, scalar_first=True)
    assert np.array_equal(ours.as_euler("ZYX"), scipys.as_euler("ZYX"))
    assert np.array_equal(ours.as_euler("ZYX", degrees=True), scipys.as_euler("ZYX", degrees=True))
    # the 24 right-angle mountings (flight.orientation): pitch +-90 deg and angles of +-180 deg among them
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")     # both warn of the gimbal lock
        for m in right_angle_rotations():
            assert np.array_equal(QuaternionRotations.from_matrix(m).as_euler("ZYX", degrees=True),
                                  Rotation.from_matrix(m).as_euler("ZYX", degrees=True))
    with pytest.warns(UserWarning, match="Gimbal lock"):
        QuaternionRotations.from_matrix(np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])).as_euler("ZYX")


def test_from_matrix_is_scipys_to_the_bit(quats):
    m = Rotation.from_quat(quats).as_matrix()
    assert np.array_equal(QuaternionRotations.from_matrix(m).as_quat(), Rotation.from_matrix(m).as_quat())
    one = QuaternionRotations.from_matrix(m[7])
    assert one.single and one.as_matrix().shape == (3, 3) and one.magnitude() == Rotation.from_matrix(m[7]).magnitude()


def test_from_euler_apply_and_mean_follow_scipy_to_rounding(rng, quats):
    angles = np.column_stack([rng.uniform(-180, 180, 4000), rng.uniform(-89, 89, 4000), rng.uniform(-180, 180, 4000)])
    ours, scipys = QuaternionRotations.from_euler("ZYX", angles, degrees=True), Rotation.from_euler("ZYX", angles,
                                                                                                    degrees=True)
    np.testing.assert_allclose(ours.as_quat(), scipys.as_quat(), rtol=0, atol=1e-15)
    r, s = QuaternionRotations.from_quat(quats), Rotation.from_quat(quats)
    v = rng.normal(size=(quats.shape[0], 3))
    np.testing.assert_allclose(r.apply(v), s.apply(v), rtol=0, atol=1e-14)
    np.testing.assert_allclose(r.apply(v, inverse=True), s.apply(v, inverse=True), rtol=0, atol=1e-14)
    np.testing.assert_allclose(r.apply(v[0]), s.apply(v[0]), rtol=0, atol=1e-14)
    near = Rotation.from_rotvec(rng.normal(0, 0.2, (500, 3)))          # a track's attitudes about one mean
    mean = QuaternionRotations.from_quat(near.as_quat()).mean()
    assert mean.single and mean.as_matrix().shape == (3, 3)
    np.testing.assert_allclose(mean.as_matrix(), near.mean().as_matrix(), rtol=0, atol=1e-12)


def test_refusals_are_one_line_errors():
    with pytest.raises(InputError, match="zero quaternion"):
        QuaternionRotations(np.zeros((2, 4)))
    with pytest.raises(InputError, match="only intrinsic ZYX"):
        QuaternionRotations(np.array([[1.0, 0, 0, 0]])).as_euler("xyz")
