"""Fang et al. 2011: the ellipsoid fit by constrained least squares.

J. Fang, H. Sun, J. Cao, X. Zhang, Y. Tao, "A novel calibration method of magnetic compass based on ellipsoid
fitting", IEEE Trans. Instrum. Meas. 60(6), 2011, pp. 2053-2061, section III, as implemented in the MAGYC package's
benchmark methods (``magyc.benchmark_methods.ellipsoidfit.ellipsoid_fit_fang``, magyc 1.0.0 on PyPI, read for this
re-implementation; magyc itself is not a dependency: it pins numpy 1.26 and pulls jax and gtsam).

The quadric a = (a1, a2): a1 = (x^2, xy, y^2) coefficients, a2 = (xz, yz, z^2, x, y, z, 1) coefficients of the
design matrix S, minimises |S a|^2 subject to a1^T C a1 = 4 a_x2 a_y2 - a_xy^2 = 1 (C = [[0,0,2],[0,-1,0],[2,0,0]]),
which keeps the fit an ellipse in every horizontal section: with S^T S = [[S11, S12], [S12^T, S22]], a1 is the
eigenvector of C^-1 (S11 - S12 S22^-1 S12^T) with the largest eigenvalue and a2 = -S22^-1 S12^T a1. Then the centre
-A^-1 b / 2 and the symmetric square root of A give the hard iron and the correction (W = G, b = G (m - o)).

Differences from magyc, on purpose: the data are centred and scaled before forming S^T S (the same quadric,
better conditioned), the symmetric eigen-solver of the generalised problem is not available for the indefinite C so
``eig`` is used as in magyc, and W is scaled to the geometric-mean radius (magyc leaves it at an arbitrary scale and
its returned calibrated field uses ``reshape`` where a transpose is meant; its offset and matrix are unaffected).
"""

from __future__ import annotations

import numpy as np

from compasscal.data.calibration import Calibration

from .ellipsoid import quadric_calibration

C11 = np.array([[0.0, 0.0, 2.0], [0.0, -1.0, 0.0], [2.0, 0.0, 0.0]])


def fit_fang(mag: np.ndarray, units: str) -> Calibration:
    """Hard iron and symmetric W by Fang et al.'s constrained least squares; ValueError when it finds no ellipsoid."""
    mu = mag.mean(axis=0)
    s = float(np.linalg.norm(mag - mu, axis=1).mean())
    x, y, z = ((mag - mu) / s).T
    S = np.column_stack([x * x, x * y, y * y, x * z, y * z, z * z, x, y, z, np.ones_like(x)])
    M = S.T @ S
    S11, S12, S22 = M[:3, :3], M[:3, 3:], M[3:, 3:]
    reduced = S11 - S12 @ np.linalg.solve(S22, S12.T)
    vals, vecs = np.linalg.eig(np.linalg.solve(C11, reduced))
    vals, vecs = vals.real, vecs.real
    if not np.any(vals > 0):
        raise ValueError("Fang's constrained fit found no positive eigenvalue (no ellipse-specific solution)")
    a1 = vecs[:, int(np.argmax(vals))]
    a2 = -np.linalg.solve(S22, S12.T @ a1)
    a = np.concatenate([a1, a2])
    A = np.array([[a[0], a[1] / 2, a[3] / 2], [a[1] / 2, a[2], a[4] / 2], [a[3] / 2, a[4] / 2, a[5]]])
    return quadric_calibration(A, a[6:9], a[9], mu, s, units, "Fang 2011 ellipsoid")
