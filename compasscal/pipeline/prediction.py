"""The predicted heading error a user is shown: the parameter part the refusal threshold judges, plus what no fit
can determine from these data.

On real recordings the parameter covariance alone predicted 2-13x less than the realised error
(benchmarks/real/DIAGNOSIS.md, item 3). What it misses, largest first:

* the magnetometer's time lag, which the fit compensates but no ArduPilot parameter carries: what it costs at the
  recording's rates (``pipeline.lag``), predicted but not judged by the refusal threshold;
* what the calibration leaves in the field: the radial residual's 1-s window means beyond its noise
  (``structure_misfit_deg``), or a simpler model's misfit (``judge.add_model_misfit``), the larger once;
* the residuals' correlation in time, which leaves fewer independent samples than readings: the covariance widened
  per attitude by a Newey-West block sandwich (``score_meat``; ``judge.judge``'s lag-1 figure is part of it), of
  what the fitted field strength does not absorb (``strength_free``);
* for the input returned as it stands (``identity``): its own held-back misfit.

These are the *predicted* heading error (``level`` / ``tilt30``), all measured on the recording, and the refusal
threshold (--max-heading-error) applies to the whole of it but the lag part (``quality.judged_heading_error_deg``).
What the recording cannot tell is kept apart:

* the unknown magnetometer-to-body rotation of a sensor-frame (magnetometer-only) fit: a prior of
  MISALIGNMENT_PRIOR_DEG per axis, propagated per attitude like the parameter covariance (dW = [e_k]x W), is
  reported under ``assumed`` with what it costs and how to measure it, never counted as predicted (issue 20: it was
  91-99 % of the stated error on the BROAD trials, which made the prediction a constant);
* where a part cannot be predicted at all, ``unpredicted`` names it and a warning says why.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..data.recording import Recording
from ..estimators.base import FitResult
from ..quality import figures as quality
from ..geometry.rotations import skew
from ..core.arrays import row_norms
from ..core.limits import DEFAULT_DIP_DEG
from . import assumed_dip, represent

#: 1-sigma prior per axis (deg) of the magnetometer-to-body rotation a sensor-frame fit cannot see: 1-2 deg of
#: misalignment are common on real boards (/work/shared/estimation-notes.md; the README's warning); the optical
#: truth of the BROAD trials shows 0.8-2.2 deg. The low end, because the prediction is a 1-sigma figure.
MISALIGNMENT_PRIOR_DEG = 1.0


#: how the assumed rotation is measured instead of assumed (stated with it)
MEASURE_MISALIGNMENT = ("record with an accelerometer and hold the sensor still in several tilted attitudes (auto then "
                        "fits the rotation jointly, full-accel, and checks it on held-back samples), or compare the "
                        "heading with a known reference ('compasscal heading')")


def _worst_deg(var: np.ndarray) -> float:
    return float(np.degrees(np.sqrt(np.max(np.clip(var, 0, None)))))


# ------------------------------------------------------------------------------------- what the recording measures
#: the window the residual's structure is measured over: white noise averages out within it, and what persists is
#: the error of attitudes held that long (what changes faster is not in this term; the lag part, per sample, and the
#: misfit carry what the recording measures of it)
STRUCTURE_WINDOW_S = 1.0
#: windows the structure figure needs at least (fewer: not measured)
MIN_WINDOWS = 5
#: rows the misfit reads at most (MISFIT_STRETCHES evenly spaced stretches of consecutive rows beyond)
MISFIT_MAX_SAMPLES = 200_000
MISFIT_STRETCHES = 20
#: rows per chunk of the per-sample score vectors (12 floats each: bounded memory on 1e6 rows)
_SCORE_CHUNK = 1 << 16


def newey_west_block(n: int) -> int:
    """Samples per block of the correlation estimate: Newey and West's (1994) bandwidth rule 4 (n / 100)^(2/9)
    (11 samples at 8000, 31 at 1e6), a textbook choice, not set on any recording."""
    return max(1, int(4.0 * (n / 100.0) ** (2.0 / 9.0)))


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


def _windows(t_s: np.ndarray | None, n: int, window_s: float, rows_per_window: int) -> np.ndarray:
    """Window number of each row: consecutive ``window_s`` stretches of time, or of ``rows_per_window`` rows
    without time stamps."""
    if t_s is None:
        return np.arange(n) // max(rows_per_window, 1)
    t = np.asarray(t_s, dtype=np.float64)
    w = np.floor((t - np.nanmin(t)) / window_s)
    return np.unique(np.nan_to_num(w, nan=-1.0), return_inverse=True)[1]


def white_noise_var(r: np.ndarray) -> float:
    """Variance of the white noise of a series in time order, from its second differences (robust: MAD), which
    cancel slow structure; 0 with fewer than 10 of them."""
    d2 = np.diff(np.asarray(r, dtype=np.float64), 2)
    return float((1.4826 * np.median(np.abs(d2 - np.median(d2)))) ** 2 / 6.0) if d2.size >= 10 else 0.0


def input_misfit_deg(rec: Recording, scatter_pct: float) -> float:
    """What the input returned as it stands (``identity``) leaves, as heading: sqrt(2) x its held-back field scatter
    (``identity.identity_check``; as a simpler model's misfit, ``judge.add_model_misfit``), its white noise apart --
    the sample noise that a heading filter's 1-s average removes, as the structure part (``structure_misfit_deg``)
    and the realised error leave it apart (tuning set: broad_16 as logged scatters by 1.72 % on held-back samples,
    1.18 % of it per-sample noise; counted whole it stated 1.39 deg of the 2.24 predicted for 0.76 realised)."""
    parts = _stretches(len(rec))
    norm = np.concatenate([row_norms(rec.mag[r]) for r in parts])
    norm = norm[np.isfinite(norm)]
    if norm.size == 0:
        return math.degrees(math.sqrt(2.0) * scatter_pct / 100.0)
    noise = white_noise_var(norm / np.median(norm))
    return math.degrees(math.sqrt(2.0 * max((scatter_pct / 100.0) ** 2 - noise, 0.0)))


def structure_misfit_deg(field_body: np.ndarray, t_s: np.ndarray | None, field_strength: float, dip_deg: float,
                         window_s: float = STRUCTURE_WINDOW_S) -> dict | None:
    """What the calibrated field does that no steady field does, held over STRUCTURE_WINDOW_S windows, as heading
    error (deg): the radial residual (|b| - F) / F, its window means, less what its white noise leaves in them.

    The radial residual is the component of the field's error the recording shows; the component heading sees --
    east, over the horizontal field H = F cos(dip) -- is taken as large (an unmodelled distortion has no reason to
    favour a direction): heading error = e / cos(dip). Window means average the noise down by their sample count;
    its share (from second differences in time, which cancel slow structure) is subtracted, so that a model that
    describes the data leaves ~0. The RMS is over field directions in the sensor (coverage cells of the windows'
    mean directions, each cell's windows sharing one weight), not over time: how long a recording rests in one
    attitude says nothing about the calibration's error elsewhere.

    The radial residual, not the field's angle to gravity: on the tuning recordings (benchmarks/real/manifest.toml)
    the angle to the accelerometer's down carried the accelerometer's own errors -- with the gyro-carried 1-s
    average of ``pipeline.lag.down_in_body`` broad_16 gave 7.6 deg for 1.55 realised (raw quasi-static samples:
    117), broad_09 2.8 for 2.25 -- where the radial figure gave 1.5 and 1.0."""
    b = np.asarray(field_body, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        r = np.linalg.norm(b, axis=1) / field_strength
    ok = np.isfinite(r)
    if ok.sum() < 3 * MIN_WINDOWS:
        return None
    r = r[ok]
    win = _windows(None if t_s is None else np.asarray(t_s)[ok], r.size, window_s, 100)
    count = np.bincount(win)
    keep = count > 0
    means = np.bincount(win, weights=r)[keep] / count[keep]
    if means.size < MIN_WINDOWS:
        return None
    noise_var = white_noise_var(r)
    # each field direction once (the windows' mean directions in the sensor, the coverage cells): a calibration's error
    # is a function of the field's direction in the sensor, so a direction held still for 30 s is one attitude's
    # error, not thirty (tuning set: broad_01 opens with 34 s at rest 3.5 % off; counted per window its structure
    # stated 4.9 deg for the sphere model, 2.05 realised)
    direction = np.stack([np.bincount(win, weights=b[ok, j])[keep] for j in range(3)], 1)
    cell = np.unique(quality.cell_index(direction), return_inverse=True)[1]
    weight = 1.0 / np.bincount(cell)[cell]
    weight /= weight.sum()
    centre = float(weight @ means)   # a constant field strength error costs no heading
    structure = max(float(weight @ ((means - centre) ** 2 - noise_var / count[keep])), 0.0)
    cos_dip = max(math.cos(math.radians(dip_deg)), 0.1)
    return {"misfit_deg": math.degrees(math.sqrt(structure)) / cos_dip, "windows": int(means.size),
            "directions": int(cell.max() + 1), "noise_pct": 100.0 * math.sqrt(noise_var),
            "structure_pct": 100.0 * math.sqrt(structure)}


def _stretches(n: int) -> list[slice]:
    """All rows, or MISFIT_STRETCHES evenly spaced stretches of consecutive rows totalling MISFIT_MAX_SAMPLES."""
    if n <= MISFIT_MAX_SAMPLES:
        return [slice(0, n)]
    size = MISFIT_MAX_SAMPLES // MISFIT_STRETCHES
    return [slice(int(s), int(s) + size) for s in np.linspace(0, n - size, MISFIT_STRETCHES)]


def recording_misfit(rec: Recording, calibrate: Callable[[np.ndarray], np.ndarray], field_strength: float,
                     dip_deg: float | None) -> dict | None:
    """``structure_misfit_deg`` of the calibration ``calibrate(mag) -> field`` on the recording (at most
    MISFIT_MAX_SAMPLES rows).

    On all samples, not held-back blocks: refitted on 7 of 10 blocks, the BROAD trials' held-back blocks left
    2-10x their realised heading error (tuning set: broad_16 14.4 deg for 1.55 realised, broad_31 7.5 for 4.4),
    since a block of a hand-held recording holds attitudes the other blocks lack and the refit extrapolates to
    them, which the calibration fitted on every block does not; with 4-13 parameters on thousands of samples what
    the fit absorbs of a misfit is a few parameters' worth."""
    parts = _stretches(len(rec))
    field = np.concatenate([calibrate(np.asarray(rec.mag[r], dtype=np.float64)) for r in parts])
    t = None if rec.t_s is None else np.concatenate([rec.t_s[r] for r in parts])
    return structure_misfit_deg(field, t, field_strength, DEFAULT_DIP_DEG if dip_deg is None else dip_deg)


def measured_parts(rec: Recording, fit: FitResult, identity: bool, dip_deg: float | None,
                   sample: Recording | None = None
                   ) -> tuple[dict | None, tuple[np.ndarray, np.ndarray, int] | None]:
    """(``recording_misfit``, ``score_meat``) of a fit with a covariance: what the calibration leaves in the field
    (not for the input returned as it stands, which carries its own held-back misfit) and how correlated its
    residuals are in time; (None, None) without a covariance. A long recording judged on its representative
    ``sample`` (``pipeline.represent``): the correlation (of which only ratios are used) summed over the sample's
    runs of consecutive rows, at the Newey-West block of all the recording's rows (on all 1e6 rows it was 0.2 s,
    issue 23)."""
    if fit.covariance is None:
        return None, None
    misfit = None if identity else recording_misfit(rec, fit.calibrated, fit.field_strength, dip_deg)
    if sample is None:
        return misfit, score_meat(rec.mag, fit.offset, fit.matrix, fit.field_strength)
    block = newey_west_block(len(rec))
    M_block, M_one, blocks, M_j = np.zeros((12, 12)), np.zeros((12, 12)), 0, np.zeros((12, 12))
    for run in represent.runs(len(sample)):
        part = _score_sums(sample.mag[run], fit.offset, fit.matrix, fit.field_strength, block)
        M_block, M_one, blocks, M_j = M_block + part[0], M_one + part[1], blocks + part[2], M_j + part[3]
    M_block, M_one = _project(strength_free(M_j, fit.matrix), M_block, M_one)   # once, over every run
    return misfit, (M_block, M_one, blocks)


def measured_misfit_deg(pred: dict, key: str | None = None) -> float:
    """The misfit part a prediction carries at ``key`` (level / tilt30; None: the larger): the largest of its
    measures of what the calibration leaves, the iron a simpler model leaves out (``judge.add_unresolved_iron``)
    among them."""
    iron = ("level", "tilt30") if key is None else (key,)
    return max((pred.get(k) or 0.0) for k in ("from_model_misfit", "from_input_misfit", "from_residual_structure",
                                              *(f"{k}_from_unresolved_iron" for k in iron)))


def unsupported_rotation(rotation_check: dict) -> list[str]:
    """What a full-accel fit asked for by name cannot predict where its rotation is observable but not validated
    (``rotation.rotation_supported``: held-back check or stability): its covariance takes the rotation as
    determined. (Where it is not observable, full-accel by name is refused, ``pipeline.run``: on the tuning trials
    broad_09 and broad_31 the fit applied 24 and 90 deg and realised 22 and 31 deg of heading error for a predicted
    3.0 and 2.1. A held-back refit does not measure it either: the joint fit refitted without 3 of 10 blocks, as a
    delete-d jackknife, stated 11.7 and 8.4 deg on the tuning trials broad_01 and broad_03 for 2.7 and 2.4 realised:
    a block of a hand-held recording holds attitudes the others lack, as ``recording_misfit`` found.)"""
    if not rotation_check or rotation_check.get("supported", True):
        return []
    observable = rotation_check.get("observability", {}).get("rotation_observable", True)
    why = "not observable from these attitudes" if not observable else "not validated on held-back samples"
    return [f"the error of the magnetometer-to-accelerometer rotation full-accel applies ({why}; --model full "
            "leaves it out)"]


def complete_prediction(pred: dict, matrix: np.ndarray, covariance: np.ndarray | None, field_strength: float,
                        frame: str, lag_part_deg: float | None, unpredicted: list[str],
                        input_misfit_deg: float | None = None, *, misfit: dict | None = None,
                        meat: tuple[np.ndarray, np.ndarray, int] | None = None,
                        inflation_applied: float = 1.0, dip_measured: bool | None = None) -> dict:
    """``pred`` (the parameter and misfit parts) completed with what the recording measures and the list of what
    could not be predicted; ``level`` / ``tilt30`` become the predicted figures: what the recording tells, nothing
    assumed.

    * ``misfit`` (``recording_misfit``): what the calibration leaves in the field's direction, as
      heading error (``from_residual_structure``). It, a simpler model's radial misfit (``from_model_misfit``) and
      the input's own (``input_misfit_deg``) measure the same thing -- what the calibration leaves in the field --
      each in part, so the largest of them enters, once.
    * ``meat`` (``score_meat``): the residuals' correlation in time. The covariance (already widened by
      ``inflation_applied``, the lag-1 figure of ``judge.judge``) is widened per attitude to what the residuals'
      1-s windows carry (``correlation_factor``); the widening is ``{key}_from_correlation``.
    * ``lag_part_deg``: what the uncompensated lag costs (``from_lag``, predicted, not judged).

    ``input_misfit_deg``: for the input returned as it stands (``identity``, kept because the fit did not beat it
    on held-back samples), what its own held-back residual costs (sqrt(2) x its field scatter, as a simpler model's
    misfit); with the fit's parameter uncertainty -- how finely this recording resolves an error of the input -- it
    is the prediction. (The fit's difference from the input as a bias over-predicted 5x on the tuning set's
    broad_01: 8.5 deg stated, 1.6 realised, since the fit is no better than the input there.)

    The unknown magnetometer-to-body rotation of a sensor-frame fit is assumed, not measured: it goes into
    ``assumed`` (its prior per axis, what it costs, the total with it, and how to measure it), never into
    ``level`` / ``tilt30``."""
    out = dict(pred)
    lag = lag_part_deg or 0.0
    out["from_lag"] = lag_part_deg
    if input_misfit_deg is not None:
        out["from_input_misfit"] = input_misfit_deg
    if misfit is not None:
        out["from_residual_structure"] = misfit["misfit_deg"]
        out["residual_structure"] = {k: misfit[k] for k in ("windows", "directions", "noise_pct", "structure_pct")}
    out["unpredicted"] = list(unpredicted)
    if covariance is None:
        return out
    dip = out.get("dip_deg_assumed") or DEFAULT_DIP_DEG
    s2 = math.radians(MISALIGNMENT_PRIOR_DEG) ** 2
    assumed: dict = {}
    for key, tilt in (("level", 0.0), ("tilt30", quality.PREDICTION_TILT_DEG)):
        extra = measured_misfit_deg(out, key) ** 2 + lag ** 2
        g = quality.heading_error_gradient(matrix, field_strength, dip, tilt)
        var = np.einsum("ni,ij,nj->n", g, covariance, g)
        if meat is not None:
            # independent residuals would make the covariance shrink as 1/N; correlated ones carry fewer samples
            factor = np.maximum(correlation_factor(g @ covariance, meat) / max(inflation_applied, 1.0), 1.0)
            out[f"{key}_from_correlation"] = _worst_deg((factor - 1.0) * var)
            out[f"{key}_correlation_inflation"] = float(np.max(factor) * max(inflation_applied, 1.0))
            var = var * factor
        out[key] = float(math.sqrt(_worst_deg(var) ** 2 + extra))
        if frame == "sensor":
            # each axis k of an unknown small rotation moves W by [e_k]x W; per attitude its variance adds
            rot_var = sum((g[:, 3:] @ (skew(np.eye(3)[k]) @ matrix).ravel()) ** 2 for k in range(3)) * s2
            assumed[key] = _worst_deg(rot_var)
            assumed[f"{key}_with_assumed"] = float(math.sqrt(_worst_deg(var + rot_var) ** 2 + extra))
    if assumed_dip.assumed(out, dip_measured):   # the dip the recording does not measure: stated apart
        widen = None if meat is None else (lambda g: np.maximum(correlation_factor(
            g @ covariance, meat) / max(inflation_applied, 1.0), 1.0))
        out["assumed_dip"] = assumed_dip.dip_span(matrix, covariance, field_strength, dip, widen)
    if assumed:
        assumed.update({"misalignment_prior_deg": MISALIGNMENT_PRIOR_DEG, "term": "the rotation between the "
                        "magnetometer's and the body's (accelerometer's) axes, unknown to a magnetometer-only fit",
                        "how_to_measure": MEASURE_MISALIGNMENT})
        out["assumed"] = assumed
    return out


__all__ = ["MISALIGNMENT_PRIOR_DEG", "MEASURE_MISALIGNMENT", "STRUCTURE_WINDOW_S", "MIN_WINDOWS", "MISFIT_MAX_SAMPLES",
           "MISFIT_STRETCHES", "newey_west_block", "radial_jacobian", "strength_free", "radial_regressors", "ar1_meat",
           "directions", "vector_lag1",
           "ar1_factor",
           "score_meat", "correlation_factor", "white_noise_var",
           "input_misfit_deg", "structure_misfit_deg",
           "recording_misfit",
           "measured_parts", "measured_misfit_deg", "unsupported_rotation", "complete_prediction"]
