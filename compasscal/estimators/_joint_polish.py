"""The large-N end of the joint fit (``full_accel``): Levenberg-Marquardt on its reduced normal equations, and the
Gauss-Newton polish on all rows from the subsample's optimum, whose check pass may read a random sample of chunks
(``_sampled_check``: the error the sample leaves in the step it takes is estimated from the sampled chunks' own
spread, and the step must pass the same cost test as a full pass's)."""

from __future__ import annotations

import numpy as np

from ..geometry import solvers


def levenberg_marquardt_reduced(evaluate, p, dof, *, max_iter, lam0=1e-4, ftol=1e-11, xtol=1e-11, stat_tol=1e-6,
                                blind_tol=1e-2, progress=None):
    """``geometry.solvers.levenberg_marquardt`` on the reduced normal equations, tried blind from the start point
    (a warm start is often within a tenth of a standard deviation). ``evaluate(p, state) -> (H, g, cost, state)``;
    ``state`` carries the attitudes of the last accepted point (or None)."""
    lm = solvers.levenberg_marquardt(evaluate, p, dof=dof, max_iter=max_iter, lam0=lam0, ftol=ftol, xtol=xtol,
                                     stat_tol=stat_tol, blind_tol=blind_tol, blind_start=True, progress=progress)
    return lm.p, lm.H, lm.g, lm.cost, lm.iterations, lm.lam, lm.converged


#: the polish's check pass (the gradient where its first step lands) reads a simple random sample of chunks first,
#: POLISH_CHECK_CHUNKS of them, doubled until the step it gives is known to POLISH_CHECK_RMS_SD; recordings of fewer
#: than 2 POLISH_CHECK_CHUNKS chunks read every chunk (the sample would save too little)
POLISH_CHECK_CHUNKS = 16
#: the sampled check's limit: the expected squared error of the step it takes (Mahalanobis, in standard deviations
#: of the all-row fit) estimated from the sampled chunks' spread (an estimate, not a bound: a heavy chunk the sample
#: misses is missed by it too), at most this squared (0.01 sd: 1e-4 of the fit's variance; the check pass's own step
#: is ~0.005 sd on the 1e6-row gyro benchmark, 28 sd from the subsample's fit)
POLISH_CHECK_RMS_SD = 0.01
#: the seed of the chunks' sample (fixed: a recording calibrates the same every run)
POLISH_CHECK_SEED = 0


def polish(prob, p, dof, *, max_iter, blind_tol=1e-2):
    """Gauss-Newton on all data from a point within a few standard deviations of the optimum (the subsample's).

    One pass accumulates the reduced normal equations; then gradient-only passes (with that J^T J) until the remaining
    step is below sqrt(blind_tol) standard deviations, which is then taken without another pass (the first of them on
    sampled chunks where the error the sample is estimated to leave in the step is small enough and its estimate of
    the cost where the step lands passes the full pass's decrease test; else on every chunk: ``_sampled_check``).
    Falls back to the damped loop if a step does not decrease the cost as predicted. Returns what
    ``levenberg_marquardt_reduced`` does and what the check read: its chunks (of all) and the rms error its sample is
    estimated to leave in the step (0 where it read every chunk)."""
    n_chunks = prob.chunk_count()
    parts: dict | None = {} if n_chunks >= 2 * POLISH_CHECK_CHUNKS else None
    H, g, cost = prob.evaluate(p, None, parts=parts)
    it, read = 0, {"chunks_read": n_chunks, "chunks": n_chunks, "rms_error_sd": 0.0}
    for it in range(1, max_iter + 1):
        try:
            dp = -np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            break
        dec = float(-g @ dp)  # predicted cost decrease of the Gauss-Newton step
        if not np.isfinite(dec):
            break
        if dec <= blind_tol * cost / dof:
            return p + dp, H, g, cost, it, 0.0, True, read
        if it == 1 and parts is not None:
            checked, g_new, cost_new, k, rms = _sampled_check(prob, p, dp, H, g, cost, dof, parts, blind_tol)
            read = {"chunks_read": k, "chunks": n_chunks, "rms_error_sd": rms}
            if checked is not None and _decreased(checked[3], cost, dec):
                return (*checked, it + 1, 0.0, True, read)
            if checked is not None:   # the sample's cost where the step lands fails the test: every chunk decides
                _, g_new, cost_new = prob.evaluate(p + dp, None, normal=False)
                read = {"chunks_read": n_chunks, "chunks": n_chunks, "rms_error_sd": 0.0}
        else:
            _, g_new, cost_new = prob.evaluate(p + dp, None, normal=False)
        if not _decreased(cost_new, cost, dec):
            break
        p, g, cost = p + dp, g_new, cost_new

    def evaluate(p_, st):
        return (*prob.evaluate(p_, None), None)

    p, H, g, cost, it2, lam, converged = levenberg_marquardt_reduced(evaluate, p, dof, max_iter=max_iter, lam0=1e-6)
    return p, H, g, cost, it + it2, lam, converged, read


def _decreased(cost_new, cost, dec) -> bool:
    """The Gauss-Newton step's acceptance test: the cost where it lands fell by at least a quarter of the decrease
    predicted (``dec``), allowing for rounding; a sampled pass's estimate of that cost meets the same test."""
    return bool(np.isfinite(cost_new) and cost_new <= cost - 0.25 * dec + 1e-9 * cost)


def _sampled_check(prob, p, dp, H, g, cost, dof, parts, blind_tol):
    """The polish's check pass on a simple random sample of chunks (a fixed seed: the same answer every run).

    Where the first step lands, the gradient is g + H dp (zero by construction) plus what the quadratic model leaves
    out, T = sum over chunks of d_j = g_j(p + dp) - g_j(p) - H_j dp; its expansion estimate from k of the K chunks,
    T^ = K/k sum d_j, has the design variance V = K^2 (1 - k/K) S^2 / k (S^2: the sampled d_j's covariance), so the
    step it gives, -H^-1 (g + H dp + T^), errs from the full check's by H^-1 (T^ - T), whose expected squared
    Mahalanobis size is tr(H^-1 V) / sigma^2. Where that is at most POLISH_CHECK_RMS_SD^2 and the step itself below
    sqrt(blind_tol) sd, it is taken: ((p, H, g, cost) at its end, None, None, k, the rms error). Else k doubles; at K
    the pass is complete and (None, its gradient, its cost, K, 0) are those of a full pass to the bit (summed in
    chunk order)."""
    K = len(parts)
    order = np.random.default_rng(POLISH_CHECK_SEED).permutation(K)
    new: dict = {}
    normals: dict = {}   # the sampled chunks' J^T J
    sigma2 = cost / dof
    k = POLISH_CHECK_CHUNKS
    while k < K:
        prob.evaluate(p + dp, None, normal=False, parts=new, only=sorted(int(j) for j in order[len(new):k]))
        sel = order[:k]
        for j in sel:
            if j not in normals:
                normals[j] = prob.chunk_normal(parts[j])
        d = np.array([new[j][0] - parts[j][0] - normals[j] @ dp for j in sel])
        g_hat = g + H @ dp + (K / k) * d.sum(axis=0)
        V = K * K * (1.0 - k / K) * np.cov(d, rowvar=False) / k
        dp2 = -np.linalg.solve(H, g_hat)
        err2 = float(np.trace(np.linalg.solve(H, V))) / sigma2
        if float(-g_hat @ dp2) <= blind_tol * sigma2 and err2 <= POLISH_CHECK_RMS_SD ** 2:
            # the cost where the first step lands: the quadratic model's plus the sampled chunks' departure from it
            left = sum(new[j][2] - parts[j][2] - 2.0 * parts[j][0] @ dp - dp @ normals[j] @ dp for j in sel)
            landed = cost + float(2.0 * g @ dp + dp @ H @ dp) + (K / k) * left
            return (p + dp + dp2, H, g_hat, landed), None, None, k, float(np.sqrt(err2))
        k *= 2
    prob.evaluate(p + dp, None, normal=False, parts=new, only=[j for j in range(K) if j not in new])
    g_new, cost_new = np.zeros(13), 0.0
    for j in range(K):
        g_new += new[j][0]
        cost_new += new[j][2]
    return None, g_new, cost_new, K, 0.0
