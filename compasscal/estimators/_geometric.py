"""Shared numerical core of the geometric (maximum-likelihood) estimators.

* Conditioning: every estimator works on ``x = (m - c) / s`` (``c`` the data mean, ``s`` the RMS distance from it),
  so the problem is the same whatever the unit of the data (uT, gauss, counts).
* Levenberg-Marquardt (``geometry.solvers``) whose normal equations ``J^T J`` and ``J^T r`` are accumulated chunk by chunk
  (``CHUNK`` rows at a time): memory stays flat and the cost is linear in N, with no per-sample Python loop.
* The shared end of every fit (``finish_fit``): noise, the mapping of a fit's own parameter covariance onto the 12x12 covariance of ``(offset, W row-major)`` in data units.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..core.errors import InputError
from ..geometry import solvers
from ..core.limits import MAX_JACOBIAN_CONDITION
from .base import FitResult, Frame

CHUNK = 65536

#: (row, col) of the 6 free entries of a symmetric 3x3 matrix, in parameter order
SYM_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def sym_from_vec(w: np.ndarray) -> np.ndarray:
    return np.array([[w[0], w[3], w[4]], [w[3], w[1], w[5]], [w[4], w[5], w[2]]], dtype=np.float64)


def vec_from_sym(W: np.ndarray) -> np.ndarray:
    return np.array([W[i, j] for i, j in SYM_INDEX], dtype=np.float64)


def sqrtm_psd(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric square root (eigh, never eig) and the eigenvalues of the symmetric matrix M."""
    M = (M + M.T) / 2
    lam, V = np.linalg.eigh(M)
    return (V * np.sqrt(np.clip(lam, 0.0, None))) @ V.T, lam


#: samples above which ``refine`` converges on an evenly strided subsample first (``subsample_stride``)
SUBSAMPLE_ABOVE = 4 * CHUNK


def subsample_stride(n: int, target: int = CHUNK) -> int:
    return max(1, n // target)


def chunks(n: int, chunk: int = CHUNK):
    for i in range(0, n, chunk):
        yield slice(i, min(i + chunk, n))


def condition(mag: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and scale (mean, RMS distance from the mean), computed in chunks."""
    c, s, _ = _centred(mag)
    return c, s


def _centred(mag: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """``condition(mag)`` and the conditioned data ``(mag - c) / s``, made once and stored transposed ((3, N),
    contiguous rows: what every fit's pass reads; returned as its (N, 3) view, so that ``x.T`` is no copy). Each
    chunk of centred rows is summed into the scale while in cache and then written transposed: the same figures to
    the bit as centring, summing and transposing apart, with one pass and one (N, 3) array less (issue 23)."""
    n = mag.shape[0]
    c = np.zeros(3)
    for sl in chunks(n):
        c += mag[sl].sum(axis=0)
    c /= n
    xT = np.empty((3, n))
    parts = list(chunks(n))
    d = np.empty((max((sl.stop - sl.start for sl in parts), default=0), 3))
    ss = 0.0
    for sl in parts:
        rows = np.subtract(mag[sl], c, out=d[:sl.stop - sl.start])
        ss += float(np.einsum("ij,ij->", rows, rows))
        xT[:, sl] = rows.T
    s = float(np.sqrt(ss / n))
    s = s if s > 0 and np.isfinite(s) else 1.0
    xT /= s
    return c, s, xT.T


def check_mag(mag, weights=None) -> tuple[np.ndarray, np.ndarray | None]:
    mag = np.ascontiguousarray(mag, dtype=np.float64)
    if mag.ndim != 2 or mag.shape[1] != 3:
        raise InputError(f"magnetometer samples must have shape (N, 3), got {mag.shape}")
    if not np.all(np.isfinite(mag)):
        raise InputError("magnetometer samples contain NaN or infinite values; drop those rows first")
    if weights is not None:
        weights = np.asarray(weights, dtype=np.float64).reshape(-1)
        if weights.shape[0] != mag.shape[0] or np.any(weights < 0) or not np.all(np.isfinite(weights)):
            raise InputError("weights must be N finite non-negative numbers")
    return mag, weights


@dataclass(frozen=True)
class Conditioned:
    """What every magnetometer fit starts from: the checked samples (N, 3) and weights, and the conditioned data
    ``x = (mag - c) / s`` (centre c, RMS scale s) that the fit runs on, so that it is unit-agnostic (``x`` is the
    (N, 3) view of a (3, N) contiguous array: ``x.T`` is free, ``x[i]`` a strided row)."""

    mag: np.ndarray
    weights: np.ndarray | None
    c: np.ndarray
    s: float
    x: np.ndarray
    #: when the fit started (perf_counter), for its ``time_s``
    t0: float = field(default_factory=time.perf_counter)

    @property
    def n(self) -> int:
        return int(self.mag.shape[0])

    @property
    def sw(self) -> np.ndarray | None:
        """Square roots of the weights, which multiply residual and Jacobian rows."""
        return None if self.weights is None else np.sqrt(self.weights)


def weighted(r: np.ndarray, JT: np.ndarray, sw: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Residuals and (transposed) Jacobian scaled by the square roots of the weights; unchanged without."""
    if sw is None:
        return r, JT
    JT *= sw
    return r * sw, JT


def conditioned(mag, weights=None) -> Conditioned:
    """Check the samples (``check_mag``) and condition them (``condition``)."""
    t0 = time.perf_counter()
    mag, weights = check_mag(mag, weights)
    c, s, x = _centred(mag)
    return Conditioned(mag=mag, weights=weights, c=c, s=s, x=x, t0=t0)


ResJac = Callable[..., tuple[np.ndarray, np.ndarray]]


def accumulate(fun: ResJac, p: np.ndarray, arrays: Sequence[np.ndarray | None], n: int,
               chunk: int = CHUNK) -> tuple[np.ndarray, np.ndarray, float]:
    """Sum J^T J, J^T r and r^T r over the chunks. ``fun(p, *chunk_arrays) -> (r (k,), J^T (P, k))``.

    Arrays are sliced along their LAST axis (data are stored transposed, (3, N), so that every per-sample
    operation runs on contiguous rows)."""
    P = p.size
    H = np.zeros((P, P))
    g = np.zeros(P)
    cost = 0.0
    for sl in chunks(n, chunk):
        r, JT = fun(p, *[None if a is None else a[..., sl] for a in arrays])
        H += JT @ JT.T
        g += JT @ r
        cost += float(r @ r)
    return H, g, cost


def levenberg_marquardt(fun: ResJac, p0: np.ndarray, arrays: Sequence[np.ndarray | None], n: int, *,
                        max_iter: int = 60, ftol: float = 1e-12, xtol: float = 1e-11, lam0: float = 1e-4,
                        chunk: int = CHUNK, progress: Callable[[float], None] | None = None,
                        stat_tol: float = 1e-6, blind_tol: float = 1e-2) -> dict:
    """``geometry.solvers.levenberg_marquardt`` on chunk-accumulated normal equations (one pass over the data per
    trial step). Returns p, H (= J^T J at p), g, cost, iterations, lambda, converged."""

    def evaluate(p, _state):
        return (*accumulate(fun, p, arrays, n, chunk), None)

    p0 = np.asarray(p0, dtype=np.float64)
    return solvers.levenberg_marquardt(evaluate, p0, dof=max(n - p0.size, 1), max_iter=max_iter, lam0=lam0,
                                       ftol=ftol, xtol=xtol, stat_tol=stat_tol, blind_tol=blind_tol,
                                       progress=progress).as_dict()


def output_jacobian(to_output: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], p: np.ndarray,
                    rel_step: float = 1e-6) -> np.ndarray:
    """d(offset, W row-major)/d(p), (12, P), by central differences (P small, the map is cheap and smooth)."""
    def flat(q):
        o, W = to_output(q)
        return np.concatenate([o, W.ravel()])
    return solvers.numeric_jacobian(flat, p, solvers.relative_steps(p, rel_step))


def output_covariance(to_output: Callable, p: np.ndarray, cov_params: np.ndarray, *,
                      flipped: bool = False) -> np.ndarray:
    """12x12 covariance of (offset, W row-major) from the covariance of the estimator's own parameters.

    ``flipped``: W was negated after ``to_output`` (det < 0); the covariance is of the W handed out."""
    Jo = output_jacobian(to_output, p)
    if flipped:
        Jo[3:12] *= -1.0
    return Jo @ cov_params @ Jo.T


def matrix_diagnostics(W: np.ndarray, info: dict, warnings: list[str], *, symmetric_expected: bool) -> None:
    """Record condition number, determinant and definiteness of W (never fixes them silently)."""
    sv = np.linalg.svd(W, compute_uv=False)
    det = float(np.linalg.det(W))
    info["condition_number"] = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    info["determinant"] = det
    info["singular_values"] = sv.tolist()
    if symmetric_expected:
        ev = np.linalg.eigvalsh((W + W.T) / 2)
        info["min_eigenvalue"] = float(ev[0])
        if ev[0] <= 0:
            warnings.append(f"fitted matrix is not positive definite (eigenvalues {ev.round(6).tolist()}): "
                            "the data do not determine an ellipsoid")
    if not np.isfinite(info["condition_number"]) or info["condition_number"] > 1e3:
        warnings.append(f"fitted matrix is near-singular (condition number {info['condition_number']:.3g}, "
                        f"det {det:.3g})")


def diagnose(W: np.ndarray, info: dict, warnings: list[str], *, converged: bool, iterations: int,
             symmetric_expected: bool, jacobian_limit: float = MAX_JACOBIAN_CONDITION,
             solver: str = "Levenberg-Marquardt") -> None:
    """Everything a fit reports about itself: W's condition, the Jacobian's, and whether the solver converged."""
    matrix_diagnostics(W, info, warnings, symmetric_expected=symmetric_expected)
    jc = info.get("jacobian_condition", 0.0)
    if not np.isfinite(jc) or jc > jacobian_limit:
        warnings.append(f"ill-conditioned fit (Jacobian condition {jc:.3g} > {jacobian_limit:g}): the samples do not "
                        "cover enough orientations to determine every parameter; see the covariance")
    if not converged:
        warnings.append(f"{solver} did not converge in {iterations} iterations")


def finish_fit(data: Conditioned, *, name: str, n_params: int, lm: dict, to_output: Callable, fitted_strength: float,
               field_strength: float | None, warnings: list[str], info: dict,
               progress: Callable[[float], None] | None = None,
               may_flip: bool = True, covariance_info: Callable[[np.ndarray], dict] | None = None) -> FitResult:
    """The shared end of the magnetometer-only geometric fits (sphere, axis, full).

    Noise variance from the residual cost (weights are relative inverse variances, so scale-free), parameter
    covariance ``sigma^2 (J^T J)^-1`` mapped onto (offset, W), the sign flip of a negated W (``|W (m - o)|`` cannot
    tell W from -W), the self-diagnosis and the FitResult. ``fitted_strength`` is the strength the fit found (used
    when ``field_strength`` is None); ``info`` the estimator's own figures, to which ``covariance_info(cov_params)``
    may add figures from the covariance of its own parameters."""
    n, weights, s = data.n, data.weights, data.s
    p = lm["p"]
    n_used = n if weights is None else int(np.count_nonzero(weights))
    sigma2_n = lm["cost"] / max(n_used - n_params, 1)
    Hinv, hcond = solvers.safe_inverse(lm["H"])
    o, W = to_output(p)
    flipped = bool(may_flip and np.linalg.det(W) < 0)
    if flipped:
        W = -W
        info["sign_flipped"] = True
    cov = output_covariance(to_output, p, sigma2_n * Hinv, flipped=flipped)
    info.update({"jacobian_condition": float(np.sqrt(hcond)), "iterations": lm["iterations"], "lambda": lm["lambda"],
                 "final_cost": lm["cost"] * s * s, "noise_std": float(np.sqrt(sigma2_n) * s)})
    if covariance_info is not None:
        info.update(covariance_info(sigma2_n * Hinv))
    info["time_s"] = time.perf_counter() - data.t0
    diagnose(W, info, warnings, converged=lm["converged"], iterations=lm["iterations"], symmetric_expected=True)
    if progress is not None:
        progress(1.0)
    F = float(field_strength) if field_strength is not None else float(fitted_strength)
    return FitResult(model=name, offset=o, matrix=W, field_strength=F, n_params=n_params, n_samples=n,
                     frame=Frame.SENSOR, covariance=cov, converged=lm["converged"], iterations=lm["iterations"],
                     warnings=warnings, info=info)


#: the all-data pass after a subsample's fit takes its Gauss-Newton step without another pass when the predicted
#: decrease is within POLISH_BLIND_FACTOR times what the subsample's own scatter explains: a subsample of n of the N
#: rows lands ~sqrt(N / n) all-data standard deviations from the all-data optimum (decrease ~ P (N / n) sigma^2 for P
#: parameters), where the problem is quadratic to O(distance / field): from there one step is the all-data optimum
#: to ~1e-3 of its standard deviation (tests/estimators/test_refine_polish.py), and a second pass (0.4 s per 1e6
#: rows, issue 23) would move it by no more. A larger decrease (a subsample unlike the whole) runs the full loop.
POLISH_BLIND_FACTOR = 10.0


def polish_step(H: np.ndarray, g: np.ndarray, cost: float, *, dof: int, n: int, n_sub: int,
                factor: float = POLISH_BLIND_FACTOR) -> tuple[np.ndarray, float] | None:
    """The Gauss-Newton step from a subsample's optimum and the cost the quadratic model predicts at its end, or
    None when the predicted decrease exceeds ``factor`` P (n / n_sub) sigma^2 (see POLISH_BLIND_FACTOR)."""
    try:
        step = -np.linalg.solve(H, g)
    except np.linalg.LinAlgError:
        return None
    decrease = float(-g @ step)
    sigma2 = cost / max(dof, 1)
    if not (np.all(np.isfinite(step)) and 0.0 <= decrease <= factor * g.size * (n / max(n_sub, 1)) * sigma2):
        return None
    return step, cost - decrease


def refine(resjac, p0, x, sw, n, *, chunk=CHUNK, progress=None, max_iter=60, subsample_above=None):
    """LM to convergence; for large N first on an evenly strided subsample, then one pass on all data and its
    Gauss-Newton step (``polish_step``; the full loop if that step is larger than the subsample explains), so the
    cost stays ~1 pass over the data."""
    xT = np.ascontiguousarray(x.T)
    if n > (SUBSAMPLE_ABOVE if subsample_above is None else subsample_above):
        stride = subsample_stride(n, CHUNK)
        xs = np.ascontiguousarray(xT[:, ::stride])
        ss = None if sw is None else np.ascontiguousarray(sw[::stride])
        sub = levenberg_marquardt(resjac, p0, (xs, ss), xs.shape[1], chunk=chunk, max_iter=max_iter)
        if progress is not None:
            progress(0.5)
        p0 = sub["p"]
        H, g, cost = accumulate(resjac, p0, (xT, sw), n, chunk)
        polish = polish_step(H, g, cost, dof=max(n - p0.size, 1), n=n, n_sub=xs.shape[1]) if sub["converged"] \
            else None
        if polish is not None:
            return {"p": p0 + polish[0], "H": H, "g": np.zeros_like(g), "cost": polish[1],
                    "iterations": sub["iterations"] + 1, "lambda": 0.0, "converged": True}
        lm = levenberg_marquardt(resjac, p0, (xT, sw), n, chunk=chunk, max_iter=max_iter, ftol=1e-10,
                                   lam0=1e-8)
        lm["iterations"] += sub["iterations"]
        return lm
    return levenberg_marquardt(resjac, p0, (xT, sw), n, chunk=chunk, progress=progress, max_iter=max_iter)
