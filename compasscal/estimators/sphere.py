"""Offset-only fit: the samples lie on a sphere |m - o| = r (4 parameters: offset, radius).

Algebraic linear start (|x|^2 = 2 o.x + k, least squares from the chunk-accumulated scatter matrix of the
conditioned data), then geometric maximum-likelihood refinement of |x - o| - r by Levenberg-Marquardt. For a sphere
the geometric residual is already the normalised (Sampson) one. W = (F / r) I with F = field_strength when given;
otherwise W = I and field_strength = r (det W = 1, the shared scale rule).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..data.calibration import Model
from . import _geometric as G
from ._algebraic import algebraic_sphere_from_scatter, scatter
from .base import FitResult

NAME = Model.SPHERE
N_PARAMS = 4
NEEDS_ACCEL = False


def _resjac(p, xT, sw):
    y = [xT[0] - p[0], xT[1] - p[1], xT[2] - p[2]]
    ny = np.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
    r = ny - p[3]
    iny = 1.0 / ny
    JT = np.empty((4, xT.shape[1]))
    for k in range(3):
        JT[k] = -y[k] * iny
    JT[3] = -1.0
    return G.weighted(r, JT, sw)


def fit(mag, *, accel=None, field_strength=None, weights=None, progress: Callable[[float], None] | None = None,
        chunk: int = G.CHUNK) -> FitResult:
    d = G.conditioned(mag, weights)
    o0, r0 = algebraic_sphere_from_scatter(scatter(d.x, d.weights))
    lm = G.refine(_resjac, np.concatenate([o0, [r0]]), d.x, d.sw, d.n, chunk=chunk, progress=progress)
    p, c, s = lm["p"], d.c, d.s
    warnings: list[str] = []

    def to_output(q):
        W = np.eye(3) * (field_strength / (q[3] * s) if field_strength is not None else 1.0)
        return c + s * q[:3], W

    if p[3] <= 0:
        warnings.append("fitted radius is not positive")
    return G.finish_fit(d, name=NAME, n_params=N_PARAMS, lm=lm, to_output=to_output, fitted_strength=float(p[3] * s),
                        field_strength=field_strength, warnings=warnings,
                        info={"radius": float(p[3] * s)}, progress=progress, may_flip=False,
                        covariance_info=lambda cov: {"radius_std": float(np.sqrt(cov[3, 3]) * s)})
