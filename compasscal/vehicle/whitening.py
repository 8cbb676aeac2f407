"""Weighted Gauss-Newton over |b| = F and b.g = F sin(dip) per sample, with the two residuals whitened together
(their noise is correlated through the calibration matrix): the solver of tilt-aware and turn-only."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..geometry.solvers import gauss_newton, numeric_jacobian


# ================================================================================================== whitening
def whitening(c: np.ndarray, down: np.ndarray, W: np.ndarray, sigma_raw: float, sigma_g: float):
    """Per-sample Cholesky factor of the covariance of (r1, r2) = (|c| - F, c.g - F sin dip), c = W (m - o).

    cov(c) = sigma^2 W W^T; r1 sees it along u = c/|c|, r2 along g plus the gravity-direction noise times the part
    of c across g. Rows without gravity keep r1 only."""
    has = np.isfinite(down).all(axis=1)
    g = np.where(has[:, None], down, 0.0)
    rho = np.linalg.norm(c, axis=1)
    u = c / rho[:, None]
    uW, gW = u @ W, g @ W
    s2 = sigma_raw ** 2
    saa = s2 * np.sum(uW * uW, 1)
    sag = s2 * np.sum(uW * gW, 1)
    cperp = c - np.sum(c * g, 1)[:, None] * g
    sgg = s2 * np.sum(gW * gW, 1) + sigma_g ** 2 * np.sum(cperp * cperp, 1)
    c11 = np.sqrt(saa)
    c21 = np.where(has, sag / c11, 0.0)
    c22 = np.where(has, np.sqrt(np.maximum(sgg - c21 ** 2, 1e-30 * saa)), 1.0)
    return c11, c21, c22, has


def whiten(r1, r2, c11, c21, c22, has):
    e1 = r1 / c11
    e2 = np.where(has, (r2 - c21 * e1) / c22, 0.0)
    return e1, e2


def whiten_jacobian(J1, J2, c11, c21, c22, has):
    E1 = J1 / c11[:, None]
    E2 = np.where(has[:, None], (J2 - c21[:, None] * E1) / c22[:, None], 0.0)
    return E1, E2


def whitened_residual(raw_res: Callable, wts: tuple, has: np.ndarray, steps: Callable) -> Callable:
    """Residual and Jacobian for Gauss-Newton from the two raw residuals (field strength, b.g): whitened with the
    pass's fixed weights, the Jacobian by central differences with ``steps(q)`` per parameter."""
    def stacked(q):
        r1, r2 = raw_res(q)
        return np.concatenate([r1, r2])

    def residual(q):
        r1, r2 = raw_res(q)
        e1, e2 = whiten(r1, r2, *wts)
        J = numeric_jacobian(stacked, q, np.asarray(steps(q), dtype=np.float64))
        E1, E2 = whiten_jacobian(J[:r1.size], J[r1.size:], *wts)
        return np.concatenate([e1, e2[has]]), np.vstack([E1, E2[has]])

    return residual


def fit_offset_with_gravity(mag: np.ndarray, down: np.ndarray, W: np.ndarray, F: float, dip_deg: float,
                            sigma_raw: float, sigma_g: float, o0: np.ndarray | None = None, passes: int = 3):
    """Offset o (3) minimising the whitened residuals |W (m - o)| - F and W (m - o) . g - F sin(dip).

    Weights are held fixed within a Gauss-Newton pass and recomputed between passes (the weight-derivative pitfall
    of the estimation notes). Returns (o, covariance (3x3, chi2-scaled if > 1), chi2 per dof, info)."""
    sin_dip = math.sin(math.radians(dip_deg))
    has = np.isfinite(down).all(axis=1)
    g = np.where(has[:, None], down, 0.0)
    u_m = mag @ W.T
    if o0 is None:
        # linear start: 2 (W m).v - k = |W m|^2 (k = |v|^2 - F^2) and g.v = (W m).g - F sin(dip), v = W o
        A1 = np.column_stack([2 * u_m, -np.ones(len(mag))]) / (2 * F)
        b1 = np.sum(u_m * u_m, 1) / (2 * F)
        A2 = np.column_stack([g[has], np.zeros(int(has.sum()))])
        b2 = np.sum(u_m[has] * g[has], 1) - F * sin_dip
        sol, *_ = np.linalg.lstsq(np.vstack([A1, A2]), np.concatenate([b1, b2]), rcond=None)
        o0 = np.linalg.solve(W, sol[:3])
    o = np.asarray(o0, dtype=np.float64).copy()
    chi2 = float("nan")
    Hinv = np.eye(3)
    it_total = 0
    for _ in range(passes):
        c = (mag - o) @ W.T
        wts = whitening(c, down, W, sigma_raw, sigma_g)

        def residual(p):
            cc = (mag - p) @ W.T
            rho = np.linalg.norm(cc, axis=1)
            r1 = rho - F
            r2 = np.sum(cc * g, 1) - F * sin_dip
            J1 = -(cc / rho[:, None]) @ W
            J2 = -(g @ W)
            e1, e2 = whiten(r1, r2, *wts)
            E1, E2 = whiten_jacobian(J1, J2, *wts)
            keep = has
            return np.concatenate([e1, e2[keep]]), np.vstack([E1, E2[keep]])

        o, Hinv, chi2, it, _ = gauss_newton(residual, o)
        it_total += it
    cov = Hinv * max(chi2, 1.0)
    return o, cov, chi2, {"iterations": it_total, "n_field": int(len(mag)), "n_gravity": int(has.sum())}
