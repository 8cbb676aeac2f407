"""The paper's eq. (6): offset + one scale factor per axis (W diagonal, 6 parameters).

Start: adjusted least squares (see ``full``) restricted to the axis-aligned quadric
``a x^2 + b y^2 + c z^2 + d x + e y + f z + g = 0`` on the conditioned data; then maximum-likelihood refinement
of the normalised residual ``(|W (x - o)| - 1) / |W u|`` (exact Jacobian) by Levenberg-Marquardt.
Scale rule as in ``full``: ``|W (m - o)| = field_strength`` when given, else ``det W = 1`` and field_strength is the
geometric-mean radius.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..data.calibration import Model
from . import _geometric as G
from ._algebraic import algebraic_sphere_from_scatter, als_noise_variance, quadric_to_ellipsoid, scatter
from .base import FitResult

NAME = Model.AXIS
N_PARAMS = 6
NEEDS_ACCEL = False

_AXIS_MONOMIALS = (0, 1, 2, 6, 7, 8, 9)


def _resjac(p, xT, sw):
    w = p[3:]
    y = [xT[k] - p[k] for k in range(3)]
    b = [w[k] * y[k] for k in range(3)]
    nb = np.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
    inb = 1.0 / nb
    u = [bk * inb for bk in b]
    a = [w[k] * u[k] for k in range(3)]
    na = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    ina = 1.0 / na
    ah = [ak * ina for ak in a]
    q = [w[k] * ah[k] for k in range(3)]
    qu = q[0] * u[0] + q[1] * u[1] + q[2] * u[2]
    pv = [(q[k] - qu * u[k]) * inb for k in range(3)]
    r = (nb - 1.0) * ina
    JT = np.empty((6, xT.shape[1]))
    for k in range(3):
        JT[k] = (r * w[k] * pv[k] - a[k]) * ina
        JT[3 + k] = ((u[k] - r * pv[k]) * y[k] - r * ah[k] * u[k]) * ina
    return G.weighted(r, JT, sw)


def fit(mag, *, accel=None, field_strength=None, weights=None, progress: Callable[[float], None] | None = None,
        chunk: int = G.CHUNK) -> FitResult:
    d = G.conditioned(mag, weights)
    c, s = d.c, d.s
    warnings: list[str] = []
    S = scatter(d.x, d.weights)
    s2, theta = als_noise_variance(S, _AXIS_MONOMIALS)
    cn, Wn, lam, ok = quadric_to_ellipsoid(theta)
    if ok:
        p0 = np.concatenate([cn, np.diag(Wn)])
    else:
        warnings.append("the algebraic start is not an ellipsoid; starting from a sphere fit")
        cn, rn = algebraic_sphere_from_scatter(S)
        p0 = np.concatenate([cn, np.full(3, 1 / rn)])
    lm = G.refine(_resjac, p0, d.x, d.sw, d.n, chunk=chunk, progress=progress)
    p = lm["p"]

    def to_output(q):
        Wd = np.diag(q[3:])
        if field_strength is not None:
            return c + s * q[:3], field_strength * Wd / s
        det = float(np.prod(q[3:]))
        return c + s * q[:3], Wd / np.cbrt(det) if det != 0 else Wd

    det_n = float(np.prod(p[3:]))
    info = {"als_noise_std": float(np.sqrt(max(s2, 0.0)) * s), "scale_factors": (s / np.abs(p[3:])).tolist()}
    return G.finish_fit(d, name=NAME, n_params=N_PARAMS, lm=lm, to_output=to_output,
                        fitted_strength=float(s / np.cbrt(det_n)) if det_n > 0 else float("nan"),
                        field_strength=field_strength, warnings=warnings, info=info, progress=progress)
