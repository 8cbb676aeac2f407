"""``geometry.rotations.signed_permutations``: the one implementation of the 48 signed permutation matrices that
flight's orientation check (the 24 right-angle rotations) and the pipeline's gyro check (the 24 mirrors) share."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.data.axes import describe_axes, parse_axes
from compasscal.flight.orientation import right_angle_rotations
from compasscal.geometry.rotations import signed_permutations
from compasscal.pipeline import kinematic


@pytest.mark.parametrize("det", [1, -1])
def test_24_distinct_signed_permutations_of_the_determinant(det):
    ms = signed_permutations(det)
    assert len(ms) == 24
    assert len({m.tobytes() for m in ms}) == 24
    for m in ms:
        assert np.array_equal(np.abs(m).sum(axis=0), np.ones(3)) and np.array_equal(np.abs(m).sum(axis=1), np.ones(3))
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=0)
        assert np.linalg.det(m) == pytest.approx(det)


def test_together_every_signed_permutation_in_the_documented_order():
    # the 48 = 3! permutations x 2^3 sign choices, each once; ordered by permutation, then signs (ties are broken
    # by it): the identity permutation's come first, +1 before -1 from the last axis back
    together = {m.tobytes() for det in (1, -1) for m in signed_permutations(det)}
    assert len(together) == 48
    assert np.array_equal(signed_permutations(1)[0], np.eye(3))
    assert np.array_equal(signed_permutations(1)[1], np.diag([1.0, -1.0, -1.0]))
    assert np.array_equal(signed_permutations(-1)[0], np.diag([1.0, 1.0, -1.0]))
    swap = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])   # the second permutation (0, 2, 1), all signs +
    assert np.array_equal(signed_permutations(-1)[4], swap)
    with pytest.raises(ValueError):
        signed_permutations(0)


def test_flight_and_the_gyro_check_use_it():
    assert all(np.array_equal(a, b) for a, b in zip(right_angle_rotations(), signed_permutations(1)))
    mirrors = kinematic._MIRRORS
    assert len(mirrors) == 24
    for name, Q in mirrors.items():
        assert np.linalg.det(Q) == pytest.approx(-1)
        # named by the axes it reads the field as: b @ Q = (b[name[0]], ...), the --axes form (data.axes)
        assert name == describe_axes(Q.T)
        b = np.array([1.0, 2.0, 3.0])
        np.testing.assert_array_equal(b @ Q, parse_axes(name, allow_left_handed=True) @ b)
