"""The residuals' correlation in time, as the prediction widens the parameter covariance by it
(``pipeline.prediction``): the radial residual's regressors, the AR(1) and Newey-West block sandwich meats, and
the per-direction variance factors they give. Moved out of ``pipeline.prediction`` (module size); it re-exports
every name."""

from __future__ import annotations

import math

import numpy as np

#: windows (blocks) a correlation figure needs at least (fewer: not measured; also the structure figure's minimum)
MIN_WINDOWS = 5
#: rows per chunk of the per-sample score vectors (12 floats each: bounded memory on 1e6 rows)
_SCORE_CHUNK = 1 << 16


def newey_west_block(n: int) -> int:
    """Samples per block of the correlation estimate: Newey and West's (1994) bandwidth rule 4 (n / 100)^(2/9)
    (11 samples at 8000, 31 at 1e6), a textbook choice, not set on any recording."""
    return max(1, int(4.0 * (n / 100.0) ** (2.0 / 9.0)))


def newey_west_meat(score: np.ndarray, lags: int | None = None) -> np.ndarray:
    """Newey and West's long-run covariance of the rows of ``score`` (n, k): their sum of outer products plus the
    Bartlett-weighted lags up to ``lags`` (default ``newey_west_block(n)``; the sandwich's meat for a regression's
    scores)."""
    lags = newey_west_block(len(score)) if lags is None else max(0, int(lags))
    meat = score.T @ score
    for lag in range(1, lags + 1):
        shared = score[lag:].T @ score[:-lag]
        meat += (1.0 - lag / (lags + 1.0)) * (shared + shared.T)
    return meat


def _unit_field(mag: np.ndarray, offset: np.ndarray, matrix: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(m - o with zero rows where not finite, unit W (m - o) (zero rows there), |W (m - o)|, finite)."""
    c = np.asarray(mag, dtype=np.float64) - offset
    b = c @ np.asarray(matrix, dtype=np.float64).T
    norm = np.linalg.norm(b, axis=1)
    ok = np.isfinite(norm) & (norm > 0)
    u = np.where(ok[:, None], b / np.where(ok, norm, 1.0)[:, None], 0.0)
    return np.where(ok[:, None], c, 0.0), u, norm, ok


def _jacobian(c: np.ndarray, u: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    return np.concatenate([-(u @ np.asarray(matrix, dtype=np.float64)), np.einsum("ni,nj->nij", u, c).reshape(-1, 9)],
                          1)


def radial_jacobian(mag: np.ndarray, offset: np.ndarray, matrix: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d r_i / d(o, W row-major) per sample (N, 12), |W (m_i - o)|, finite): the regressors of the radial residual
    r_i = |W (m_i - o)| - F (zero rows where not finite)."""
    c, u, norm, ok = _unit_field(mag, offset, matrix)
    return _jacobian(c, u, matrix), norm, ok


def radial_regressors(mag: np.ndarray, offset: np.ndarray, matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(``radial_jacobian``'s J, the unit field directions ``directions``) from one pass: what ``ar1_meat`` reads."""
    c, u, _, _ = _unit_field(mag, offset, matrix)
    return _jacobian(c, u, matrix), u


def strength_free(M_one: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """P (12 x 12) taking a parameter direction a to P a, whose regressors J P a are orthogonal to the field
    strength's, J k = |W (m - o)| (k = (0, W row-major): the scale of W); ``M_one`` = J' J.

    The covariance a fit hands out fixes the scale (det W = 1 with the strength fitted, ``full``): C = T C_free T',
    T = I - k n', so a = C g = C_free g - c k, and J a carries c |b|, a near-constant series, beside the influence
    vector h = J C_free g of the heading's error on the residuals. h is orthogonal to J k (k' J'J C_free g = g' k
    = 0: heading does not see the scale), so P a = C_free g exactly: P = I - k (J'J k)' / (k' J'J k). A sandwich
    meat on a instead counts the fitted strength's own variance (what a drifting gain or field strength leaves,
    the most correlated series there is) as the heading's: on magcal_fixture_ab's 14 shots (tuning) it made the
    AR(1) factor 2.2 where P a gives 1.0; on simulated magcal-style shots with a gain drift it over-predicted where
    the lag-1 read high (tests/pipeline/test_prediction_fewshots.py). Where the covariance is C_free's already (a
    given strength) P a = a, up to the difference of the radial and the fit's normalised residual."""
    k = np.concatenate([np.zeros(3), np.asarray(matrix, dtype=np.float64).ravel()])
    Mk = M_one @ k
    d = float(k @ Mk)
    return np.eye(12) - np.outer(k, Mk) / d if d > 0 else np.eye(12)


def _project(P: np.ndarray, *meats: np.ndarray) -> list[np.ndarray]:
    """P' M P of each, entries at rounding of M's own zeroed (a series the strength absorbs whole then has no
    factor of its own: 1)."""
    out = []
    for M in meats:
        R = P.T @ M @ P
        R[np.abs(R) < 1e-12 * float(np.abs(M).max(initial=0.0))] = 0.0
        out.append(R)
    return out


def ar1_meat(mag: np.ndarray, offset: np.ndarray, matrix: np.ndarray, rho: float, vector: bool = False,
             regressors: tuple[np.ndarray, np.ndarray] | None = None, free_strength: bool = True
             ) -> tuple[np.ndarray, np.ndarray] | None:
    """(J' S J, J' J) for the radial residual's regressors J (``radial_jacobian``, rows in time order) and the
    AR(1) correlation S_ij = rho^|i - j|: the meat of the least-squares sandwich under residuals correlated as
    AR(1) with lag-1 ``rho``, and the white one. In a direction a of the parameters (a = covariance x gradient) the
    variance grows by a' J'SJ a / a' J'J a = 1 + 2 sum_k rho^k c_k(a), c_k the lag-k autocorrelation of the
    regressor series J a: (1 + rho) / (1 - rho), the variance factor of a mean, where the regressors change
    slowly between samples (a hand-held recording at tens of Hz), about 1 where they jump between unrelated
    attitudes (a few static shots, whose order says little about their residuals' information).

    ``vector``: the correlation is the magnetometer's own, per axis (an offset drifting from sample to sample),
    which the radial residual sees along each sample's field direction u_i: S_ij = rho^|i - j| u_i . u_j
    (``vector_lag1``), the same where the directions change slowly. None for rho <= 0 (no widening) or fewer
    than 3 samples. The sum over every lag exactly, in O(n) (``_ar1_causal``). ``regressors``: what
    ``radial_regressors`` returns for these arguments, where already made (they are not made again).

    ``free_strength`` (default): both restricted to what the fitted field strength does not absorb
    (``strength_free``: P' (J' S J) P, P' (J' J) P), since the directions ``ar1_factor`` is given are a fit's
    covariance times heading gradients, with the scale of W fixed."""
    if not rho > 0 or len(mag) < 3:
        return None
    J, u = radial_regressors(mag, offset, matrix) if regressors is None else regressors
    X = np.concatenate([J * u[:, k:k + 1] for k in range(3)], 1) if vector else J
    r = min(rho, 1.0 - 1e-12)
    # S = F + F' - I, F the causal (lower-triangular) part: X' S X = P + P' - X' X with P = X' (F X), one
    # one-sided sum (the anti-causal one is its transpose: X' F' X = (X' F X)')
    F = _ar1_causal(X, r)
    M = np.zeros((12, 12))
    for j in range(0, X.shape[1], 12):   # per axis of u (vector): sum_k X_k' S X_k
        Xk = X[:, j:j + 12]
        P = Xk.T @ F[:, j:j + 12]
        M += P + P.T - Xk.T @ Xk
    M, M_one = (M + M.T) / 2, J.T @ J
    if free_strength:
        M, M_one = _project(strength_free(M_one, matrix), M, M_one)
    return M, M_one


def _ar1_causal(X: np.ndarray, rho: float) -> np.ndarray:
    """f_i = sum_{j <= i} rho^(i - j) X_j down the rows, exactly, in O(n): per block of B rows the scaled cumulative
    sum rho^l cumsum(rho^-l X) (B such that rho^-B stays below 1e250), the previous block's last row carried in.
    (An FFT over every lag cost 2.3 s and 0.4 GB at 1e5 rows; scipy.signal's lfilter costs 1.6 s to import.)"""
    n = X.shape[0]
    size = n if rho >= 1.0 else max(1, min(n, int(250.0 / -math.log10(rho))))
    lags = np.arange(size, dtype=np.float64)
    up, down = rho ** lags, rho ** -lags
    out = np.empty_like(X, dtype=np.float64)
    carry = np.zeros(X.shape[1])
    for s in range(0, n, size):
        m = min(size, n - s)
        f = up[:m, None] * np.cumsum(X[s:s + m] * down[:m, None], axis=0) + (rho * up[:m])[:, None] * carry
        out[s:s + m] = f
        carry = f[-1]
    return out


def directions(mag: np.ndarray, offset: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Unit calibrated field directions W (m - o) / |W (m - o)| (zero rows where not finite)."""
    return _unit_field(mag, offset, matrix)[1]


def vector_lag1(residual: np.ndarray, u: np.ndarray) -> float:
    """The lag-1 correlation of a per-axis AR(1) noise from the radial residual it leaves: E[r_i r_i+1] =
    rho sigma^2 u_i . u_i+1, so rho = n sum r_i r_i+1 c_i / (sum r_i^2 sum c_i^2), c_i = u_i . u_i+1 (least
    squares); the residual's lag-1 autocorrelation where the directions change slowly (c = 1). 0 where undefined."""
    r = np.asarray(residual, dtype=np.float64)
    ok = np.isfinite(r)
    if ok.sum() < 3:
        return 0.0
    r, u = r[ok] - np.mean(r[ok]), u[ok]
    c = np.einsum("ij,ij->i", u[:-1], u[1:])
    den = float(np.dot(r, r) * np.dot(c, c))
    return float(r.size * np.dot(r[:-1] * r[1:], c) / den) if den > 0 else 0.0


def ar1_factor(a: np.ndarray, meat: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """Per direction (rows of ``a``), the variance factor of ``ar1_meat``'s AR(1) residuals, at least 1."""
    if meat is None:
        return np.ones(a.shape[0])
    M_rho, M_one = meat
    one = np.einsum("ni,ij,nj->n", a, M_one, a)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.einsum("ni,ij,nj->n", a, M_rho, a) / one
    return np.where(np.isfinite(ratio) & (one > 0), np.maximum(ratio, 1.0), 1.0)


def score_meat(mag: np.ndarray, offset: np.ndarray, matrix: np.ndarray, field_strength: float,
               block: int | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """(sum over blocks of S_k S_k', sum over samples of s_i s_i', blocks): the outer products of the radial
    residual's score vectors s_i = r_i d r_i / d(o, W row-major), r_i = |W (m_i - o)| - F, summed over ``block``
    consecutive samples (S_k; default ``newey_west_block``) and per sample, in time order. A covariance that
    assumes independent residuals grows, in a direction a, by a' M_block a / a' M_sample a when they are
    correlated: the block (batch-means) sandwich against the white one, with the same bread. Both restricted to
    what the fitted field strength does not absorb (``strength_free``, as ``ar1_meat``)."""
    M_block, M_one, blocks, M_j = _score_sums(mag, offset, matrix, field_strength, block)
    M_block, M_one = _project(strength_free(M_j, matrix), M_block, M_one)
    return M_block, M_one, blocks


def _score_sums(mag: np.ndarray, offset: np.ndarray, matrix: np.ndarray, field_strength: float,
                block: int | None = None) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """``score_meat``'s sums before the restriction, and J' J."""
    m = np.asarray(mag, dtype=np.float64)
    W = np.asarray(matrix, dtype=np.float64)
    n = m.shape[0]
    block = newey_west_block(n) if block is None else max(1, int(block))
    chunk = max(block, (_SCORE_CHUNK // block) * block)   # whole blocks per chunk
    M_block, M_one, M_j = np.zeros((12, 12)), np.zeros((12, 12)), np.zeros((12, 12))
    for start in range(0, n, chunk):
        s, norm, ok = radial_jacobian(m[start:start + chunk], offset, W)
        M_j += s.T @ s
        s *= np.where(ok, norm - field_strength, 0.0)[:, None]
        M_one += s.T @ s
        sums = np.add.reduceat(s, np.arange(0, s.shape[0], block), axis=0)
        M_block += sums.T @ sums
    return M_block, M_one, -(-n // block), M_j


def correlation_factor(a: np.ndarray, meat: tuple[np.ndarray, np.ndarray, int] | None) -> np.ndarray:
    """Per direction (rows of ``a`` = gradient x covariance), how much more variance the correlated residuals
    carry than independent ones: a' M_block a / a' M_sample a, at least 1 (1 where not measurable)."""
    if meat is None or meat[2] < MIN_WINDOWS:
        return np.ones(a.shape[0])
    M_block, M_one, _ = meat
    block = np.einsum("ni,ij,nj->n", a, M_block, a)
    one = np.einsum("ni,ij,nj->n", a, M_one, a)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = block / one
    return np.where(np.isfinite(ratio) & (one > 0), np.maximum(ratio, 1.0), 1.0)


__all__ = ["MIN_WINDOWS", "newey_west_block", "newey_west_meat", "radial_jacobian", "radial_regressors", "strength_free", "ar1_meat",
           "directions", "vector_lag1", "ar1_factor", "score_meat", "correlation_factor"]
