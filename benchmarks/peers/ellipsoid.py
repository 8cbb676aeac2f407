"""The plain 10-parameter ellipsoid: least-squares quadric through the magnetometer samples, nothing else.

What a user with a dozen lines of numpy gets (the baseline every calibration must beat): the smallest right singular
vector of the design matrix [x^2, y^2, z^2, 2xy, 2xz, 2yz, x, y, z, 1] on centred, scaled data (for conditioning;
the quadric is the same), centre -A^-1 b / 2, W = sqrtm(A / k) scaled to the geometric-mean radius. No bias
correction, no refinement, no accelerometer, no checks beyond A being positive definite.
"""

from __future__ import annotations

import numpy as np

from compasscal.data.calibration import Calibration


def fit_ellipsoid_algebraic(mag: np.ndarray, units: str) -> Calibration:
    """Offset and symmetric W with |W (m - o)| ~ the geometric-mean radius; ValueError when not an ellipsoid."""
    mu = mag.mean(axis=0)
    s = float(np.linalg.norm(mag - mu, axis=1).mean())
    x, y, z = ((mag - mu) / s).T
    D = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, x, y, z, np.ones_like(x)])
    v = np.linalg.svd(D, full_matrices=False)[2][-1]
    A = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    return quadric_calibration(A, v[6:9], v[9], mu, s, units, "plain ellipsoid")


def quadric_calibration(A: np.ndarray, b: np.ndarray, d: float, mu: np.ndarray, s: float, units: str,
                        model: str) -> Calibration:
    """The calibration of the quadric x^T A x + b^T x + d = 0 in the centred, scaled coordinates x = (m - mu) / s."""
    ev = np.linalg.eigvalsh(A)
    if ev[0] < 0 < ev[-1]:
        raise ValueError(f"the {model} quadric is not an ellipsoid")
    if ev[-1] < 0:
        A, b, d = -A, -b, -d
    c = np.linalg.solve(A, -b / 2)
    k = c @ A @ c - d
    w, V = np.linalg.eigh(A / k)
    if np.any(w <= 0):
        raise ValueError(f"the {model} quadric is not an ellipsoid")
    radius = s * float(np.prod(1 / np.sqrt(w))) ** (1 / 3)
    W = radius / s * (V * np.sqrt(w)) @ V.T
    return Calibration(offset=mu + s * c, matrix=W, field_strength=radius, units=units, model=model)
