"""Shared pieces of the exporter tests: calibrations and raw samples that lie on their ellipsoid."""

from __future__ import annotations

import numpy as np

from compasscal.data.calibration import Calibration

S_UT = np.array([[1.05, 0.02, -0.01], [0.02, 0.97, 0.03], [-0.01, 0.03, 1.01]])


def rotation(axis, deg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    t = np.radians(deg)
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


def make_cal(units="uT", matrix=S_UT, offset=(12.0, -30.0, 5.0), strength=50.0, frame="sensor", **kw):
    return Calibration(offset=np.asarray(offset, float), matrix=np.asarray(matrix, float), field_strength=strength,
                       units=units, model="full", frame=frame, **kw)


def raw_samples(cal, n=500, seed=0):
    """Raw readings (in the calibration's units) whose calibrated field has |.| = field strength, all directions."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return cal.invert(d * cal.field_strength)


def rel_diff(actual, expected):
    """Largest |actual - expected| / |expected| over samples (vector norms, so a near-zero component is fine)."""
    return float(np.max(np.linalg.norm(actual - expected, axis=1) / np.linalg.norm(expected, axis=1)))
