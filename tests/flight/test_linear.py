"""The in-flight fit's linear model from moments: the lag search's closed form against one fit per step."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.flight.linear import STRUCTURES, features, least_squares_rms, least_squares_rms_along


@pytest.mark.parametrize("structure", STRUCTURES)
def test_rms_along_a_direction_is_one_fit_per_step(rng, structure):
    n = 4000
    raw = rng.normal(size=(n, 3)) * 30 + np.array([5.0, -3.0, 12.0])
    phi = features(raw, rng.uniform(0, 40, n))
    b0 = raw @ np.diag([1.02, 0.97, 1.0]) + rng.normal(0, 0.4, (n, 3))
    db = rng.normal(size=(n, 3)) * 20
    w = rng.uniform(0.5, 2.0, n)
    steps = np.linspace(-0.2, 0.2, 9)
    each = [least_squares_rms(phi, b0 + s * db, w, structure) for s in steps]
    # the same sums regrouped: float64 rounding of moments of a ~1e3 uT^2 objective
    np.testing.assert_allclose(least_squares_rms_along(phi, b0, db, w, structure, steps), each, rtol=1e-9)
