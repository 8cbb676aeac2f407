"""The numerical solvers, once: one Levenberg-Marquardt loop, one numeric Jacobian, circle and ellipse fits.

Every least-squares fit in compasscal (the estimators' chunk-accumulated normal equations, the joint fit's reduced
normal equations, the vehicle workflow's small whitened problems) runs through ``levenberg_marquardt``: it only
needs a function that returns the normal equations ``(H = J^T J, g = J^T r, cost = r^T r)`` at a point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..core.errors import FitRefused

#: damping beyond which Levenberg-Marquardt gives up (the problem is singular where it stands, or no step lowers
#: the cost any more)
MAX_DAMPING = 1e12
#: smallest damping the loop goes down to after accepted steps
MIN_DAMPING = 1e-12


def damped_step(H: np.ndarray, g: np.ndarray, lam: float) -> np.ndarray | None:
    """Levenberg-Marquardt step solving (H + lam diag(H)) dp = -g (Marquardt's scaling makes it unit-free);
    None when the system is singular or the step not finite, so the caller raises the damping."""
    d = np.diag(H).copy()
    d[d <= 0] = 1e-30
    try:
        step = -np.linalg.solve(H + lam * np.diag(d), g)
    except np.linalg.LinAlgError:
        return None
    return step if np.all(np.isfinite(step)) else None


def newton_decrement(H: np.ndarray, g: np.ndarray) -> float:
    """``g^T H^-1 g``: twice the cost decrease the Gauss-Newton step predicts (inf when H is singular)."""
    try:
        return float(g @ np.linalg.solve(H, g))
    except np.linalg.LinAlgError:
        return float("inf")


#: ``evaluate(p, state) -> (H, g, cost, state)``; ``state`` is what the last accepted evaluation returned (or None)
Evaluate = Callable[[np.ndarray, Any], tuple[np.ndarray, np.ndarray, float, Any]]


@dataclass
class LMResult:
    p: np.ndarray
    H: np.ndarray
    g: np.ndarray
    cost: float
    iterations: int
    lam: float
    converged: bool
    state: Any = None

    def as_dict(self) -> dict:
        return {"p": self.p, "H": self.H, "g": self.g, "cost": self.cost, "iterations": self.iterations,
                "lambda": self.lam, "converged": self.converged}


def levenberg_marquardt(evaluate: Evaluate, p0: np.ndarray, *, dof: int, max_iter: int = 60, lam0: float = 1e-4,
                        ftol: float = 1e-12, xtol: float = 1e-11, stat_tol: float = 1e-6, blind_tol: float = 1e-2,
                        blind_start: bool = False, progress: Callable[[float], None] | None = None) -> LMResult:
    """Levenberg-Marquardt (Marquardt's diagonal scaling) with a statistical stopping rule.

    One evaluation per trial step (residual, cost and normal equations of a trial point are computed together and
    reused when the step is accepted). Stops when the cost or the parameters stop changing (``ftol``, ``xtol``), or
    when the step moved the parameters by a negligible fraction of their standard deviation
    (``step^T H step < stat_tol sigma^2``, ``sigma^2 = cost / dof``), or when the remaining Gauss-Newton step is
    below ``sqrt(blind_tol)`` standard deviations: that step is then taken without another evaluation (the cost
    changes by at most the decrement, H by O(step)). ``stat_tol = blind_tol = 0`` gives the plain rule.
    ``blind_start``: try that last rule at the start point too (a warm start from a subsample's optimum).
    """
    p = np.asarray(p0, dtype=np.float64).copy()
    H, g, cost, state = evaluate(p, None)
    lam = lam0
    converged = False
    it = 0
    if blind_start and newton_decrement(H, g) <= blind_tol * cost / dof:
        return LMResult(p - np.linalg.solve(H, g), H, g, cost, 0, lam, True, state)
    for it in range(1, max_iter + 1):
        step = damped_step(H, g, lam)
        if step is None:
            lam *= 10
            if lam > MAX_DAMPING:
                break
            continue
        p_new = p + step
        H_new, g_new, cost_new, state_new = evaluate(p_new, state)
        if np.isfinite(cost_new) and cost_new <= cost:
            sig2 = cost_new / dof
            small = (cost - cost_new) <= ftol * max(cost, 1e-300) or \
                np.max(np.abs(step)) <= xtol * (np.max(np.abs(p)) + xtol) or \
                float(step @ H @ step) <= stat_tol * sig2
            p, H, g, cost, state = p_new, H_new, g_new, cost_new, state_new
            if not small and blind_tol > 0 and newton_decrement(H, g) <= blind_tol * sig2:
                p = p - np.linalg.solve(H, g)
                small = True
            lam = max(lam / 10, MIN_DAMPING)
            if progress is not None:
                progress(min(it / max_iter, 0.99))
            if small:
                converged = True
                break
        else:
            lam *= 10
            if lam > MAX_DAMPING:
                # no step lowers a finite cost any more: a (numerical) minimum; a non-finite trial cost
                # means the fit left the region where the model is defined: not converged
                converged = bool(np.isfinite(cost_new))
                break
    return LMResult(p, H, g, cost, it, lam, converged, state)


def safe_inverse(H: np.ndarray) -> tuple[np.ndarray, float]:
    """Inverse of a PSD normal matrix (pseudo-inverse if singular) and its condition number."""
    try:
        lam = np.linalg.eigvalsh((H + H.T) / 2)
    except np.linalg.LinAlgError:   # subnormal or non-finite entries: LAPACK does not converge
        return np.full(H.shape, np.nan), float("inf")
    cond = float(lam[-1] / lam[0]) if lam[0] > 0 else float("inf")
    try:
        if not np.isfinite(cond) or cond > 1e15:
            raise np.linalg.LinAlgError
        inv = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        try:
            inv = np.linalg.pinv(H, rcond=1e-15, hermitian=True)
        except np.linalg.LinAlgError:
            return np.full(H.shape, np.nan), float("inf")
    return (inv + inv.T) / 2, cond


def gauss_newton(residual: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], p0: np.ndarray, *,
                 max_iter: int = 50, tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray, float, int, bool]:
    """Minimise |e(p)|^2 for a small dense problem, ``residual(p) -> (e, J)`` (already whitened), by
    ``levenberg_marquardt``. Returns (p, (J^T J)^-1, chi2 per degree of freedom, iterations, converged)."""

    def evaluate(p, _state):
        e, J = residual(p)
        return J.T @ J, J.T @ e, float(e @ e), e.size

    p0 = np.asarray(p0, dtype=np.float64)
    n_res = residual(p0)[0].size
    dof = max(n_res - p0.size, 1)
    lm = levenberg_marquardt(evaluate, p0, dof=dof, max_iter=max_iter, lam0=1e-6, ftol=tol, xtol=tol,
                             stat_tol=0.0, blind_tol=0.0)
    try:
        Hinv = np.linalg.inv(lm.H)
    except np.linalg.LinAlgError:
        Hinv = np.linalg.pinv(lm.H)
    return lm.p, Hinv, lm.cost / dof, lm.iterations, lm.converged


def numeric_jacobian(fun: Callable[[np.ndarray], np.ndarray], x: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian of a vector function (columns: the inputs); ``steps`` per input (0: column 0)."""
    x = np.asarray(x, dtype=np.float64)
    cols = []
    for k in range(x.size):
        h = float(steps[k])
        if h == 0:
            cols.append(np.zeros_like(np.asarray(fun(x), dtype=np.float64)))
            continue
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        cols.append((np.asarray(fun(xp)) - np.asarray(fun(xm))) / (2 * h))
    return np.stack(cols, 1)


def relative_steps(x: np.ndarray, rel_step: float = 1e-6) -> np.ndarray:
    """Difference steps ``rel_step * max(1, |x|)`` per input."""
    return rel_step * np.maximum(1.0, np.abs(np.asarray(x, dtype=np.float64)))


# ---------------------------------------------------------------------------------------------------- 2-D fits
#: points whose spread across their main direction is below this share of the spread along it lie on a line: a
#: circle through them has any radius from ~1e6 times their extent up, with a residual of rounding error only
MIN_PLANAR_SPREAD = 1e-6


def _require_curve(xy: np.ndarray) -> None:
    """Refuse points that define no circle or ellipse: fewer than 5, or (numerically) on one line."""
    if len(xy) < 5 or not np.all(np.isfinite(xy)):
        raise FitRefused(f"{len(xy)} points (finite ones needed, at least 5) define no circle or ellipse")
    s = np.linalg.svd(xy - xy.mean(axis=0), compute_uv=False)
    if not s[0] > 0 or s[1] < MIN_PLANAR_SPREAD * s[0]:
        raise FitRefused("the horizontal field lies on a line, not a circle or ellipse (the vehicle did not turn, "
                         "or the readings barely change): turn the vehicle through a full circle")


def circle_fit(xy: np.ndarray, *, radius: float | None = None) -> tuple[np.ndarray, float, np.ndarray]:
    """Least-squares circle: algebraic (Kasa) start, geometric Gauss-Newton refinement.

    Returns centre (2,), radius and the 3x3 covariance of (cx, cy, r) from the geometric residuals. ``radius``
    given: only the centre is refined (an arc of a circle of known radius), and its row and column of the
    covariance are zero. Raises FitRefused for points on a line (``MIN_PLANAR_SPREAD``)."""
    _require_curve(xy)
    x, y = xy[:, 0], xy[:, 1]
    A = np.stack([2 * x, 2 * y, np.ones_like(x)], 1)
    sol, *_ = np.linalg.lstsq(A, x * x + y * y, rcond=None)
    c = sol[:2]
    r = math.sqrt(max(sol[2] + c @ c, 1e-300)) if radius is None else float(radius)
    p = np.array([c[0], c[1], r])
    free = 3 if radius is None else 2
    for _ in range(30):
        d = xy - p[:2]
        rho = np.linalg.norm(d, axis=1)
        rho = np.where(rho > 0, rho, 1e-300)
        res = rho - p[2]
        J = np.column_stack([-d[:, 0] / rho, -d[:, 1] / rho, -np.ones_like(rho)])[:, :free]
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        p[:free] += step
        if np.max(np.abs(step)) < 1e-12 * max(p[2], 1.0):
            break
    d = xy - p[:2]
    rho = np.linalg.norm(d, axis=1)
    res = rho - p[2]
    J = np.column_stack([-d[:, 0] / rho, -d[:, 1] / rho, -np.ones_like(rho)])[:, :free]
    dof = max(len(res) - free, 1)
    cov = np.zeros((3, 3))
    try:
        cov[:free, :free] = np.linalg.inv(J.T @ J) * float(res @ res / dof)
    except np.linalg.LinAlgError:
        cov[:free, :free] = np.inf
    return p[:2], float(p[2]), cov


def _algebraic_ellipse_start(xy: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray | None:
    """(cx, cy, a11, a12, a22) of an algebraic conic on centred, scaled data, or None if it is not a sane ellipse."""
    try:
        x, y = ((xy - centre) / radius).T
        design = np.column_stack([x * x, x * y, y * y, x, y, np.ones_like(x)])
        a, b, cc, d, e, f = np.linalg.svd(design, full_matrices=False)[2][-1]
        Q0 = np.array([[a, b / 2], [b / 2, cc]])
        c0 = np.linalg.solve(2 * Q0, [-d, -e])
        k = -(c0 @ Q0 @ c0 + d * c0[0] + e * c0[1] + f)
        w, V = np.linalg.eigh(Q0 / k)
    except np.linalg.LinAlgError:
        return None
    if not (np.all(w > 0) and np.all(np.isfinite(w))):
        return None
    A0 = (V * np.sqrt(w)) @ V.T / radius
    cen = centre + radius * c0
    if np.linalg.norm(cen - centre) < 2 * radius and w.max() / w.min() < 100:
        return np.array([cen[0], cen[1], A0[0, 0], A0[0, 1], A0[1, 1]])
    return None


def _ellipse_residual(xy: np.ndarray):
    def residual(p):
        A = np.array([[p[2], p[3]], [p[3], p[4]]])
        d = xy - p[:2]
        v = d @ A          # A symmetric: rows A (p - c)
        rho = np.linalg.norm(v, axis=1)
        rho = np.where(rho > 0, rho, 1e-300)
        u = v / rho[:, None]
        J = np.column_stack([-(u @ A)[:, 0], -(u @ A)[:, 1], u[:, 0] * d[:, 0], u[:, 0] * d[:, 1] + u[:, 1] * d[:, 0],
                             u[:, 1] * d[:, 1]])
        return rho - 1.0, J
    return residual


def ellipse_fit_2d(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Ellipse ``|A (p - c)| = 1`` (A symmetric positive definite) through points (N, 2).

    Well-conditioned in three stages: centre and scale first (the circle fit, itself algebraic then geometric),
    an algebraic conic on centred, scaled data for the shape, then Gauss-Newton on the normalised radial residual
    ``|A (p - c)| - 1`` (scale-free, does not drift on partial data). Returns c, A, the 5x5 covariance of
    (cx, cy, a11, a12, a22) and the rms residual (in units of the radius)."""
    centre, radius, _ = circle_fit(xy)
    starts = [np.array([centre[0], centre[1], 1.0 / radius, 0.0, 1.0 / radius])]
    algebraic = _algebraic_ellipse_start(xy, centre, radius)
    if algebraic is not None:
        starts.insert(0, algebraic)
    residual = _ellipse_residual(xy)
    best = None
    for p0 in starts:
        p, Hinv, chi2, _, _ = gauss_newton(residual, p0, max_iter=100)
        A = np.array([[p[2], p[3]], [p[3], p[4]]])
        if not np.all(np.isfinite(p)) or np.any(np.linalg.eigvalsh(A) <= 0):
            continue
        if best is None or chi2 < best[2]:
            best = (p, Hinv, chi2)
    if best is None:
        raise FitRefused("the horizontal field of the turn does not lie on an ellipse (a disturbed field, or the "
                         "vehicle did not turn on level ground)")
    p, Hinv, chi2 = best
    A = np.array([[p[2], p[3]], [p[3], p[4]]])
    return p[:2].copy(), A, Hinv * chi2, float(math.sqrt(chi2))


__all__ = ["MAX_DAMPING", "damped_step", "newton_decrement", "LMResult", "levenberg_marquardt", "safe_inverse",
           "gauss_newton", "numeric_jacobian", "relative_steps", "circle_fit", "ellipse_fit_2d"]
