"""What the gyro says about a calibration: the held-back kinematic criterion, and the magnetometer-to-body rotation
a magnetometer-only fit cannot see.

A constant world field seen in a rotating body obeys d u / dt = -omega x u (u = b / |b|, omega the gyro's rate). A
calibration whose field *directions* are right satisfies it best, so the mean squared residual on held-back blocks
ranks calibrations by heading, where the field scatter ranks them by |b| only (issue 20: a maker-calibrated IMU was
kept as "already calibrated" on field scatter while an ellipsoid lowered its held-back heading error). And a gyro
whose axes are turned against the calibrated magnetometer's leaves a residual linear in that rotation: it measures
the mounting rotation that a sensor-frame fit leaves unknown (``estimators.timing.kinematic_rotation``). The gyro's
axes are taken as the body's (the accelerometer's): they share one chip on the IMUs this is meant for.

Never with ``--no-accel`` (``use_accel=False``: no rotation into the IMU frame, so export's advice for a rotation
it cannot write holds). Used only when the gyro makes it observable, the held-back blocks confirm it and it is
significant. On the tuning recordings (benchmarks/real/manifest.toml) it found 1.0-3.4 deg: broad_03 0.97 deg
(Mahalanobis^2 7.6; held-back heading RMS 2.74 -> 2.43 deg), broad_09 2.2 deg (277; 5.47 -> 4.04), broad_31 1.4 deg (48), broad_16 3.4 deg (126);
broad_01's 0.96 deg (2.1) is not significant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from ..data.axes import describe_axes
from ..data.calibration import Frame
from ..estimators.base import FitResult
from ..estimators.timing import LAG_MAX_POINTS, kinematic_cost, kinematic_rotation
from ..geometry.rotations import matrix_from_rotation_vector, signed_permutations, skew
from ..data.recording import Recording
from .identity import held_back_rows

#: the rotation is applied only when its Mahalanobis distance^2 from none exceeds this: the chi2 (3 dof) 90 % point,
#: set on the tuning set between broad_01 (2.1, not applied) and broad_03 (7.6, applied: 2.74 -> 2.43 deg); the 99 %
#: point (11.3) left broad_03's rotation out
KINEMATIC_ROTATION_CHI2 = 6.25
#: ... and lowers the held-back kinematic cost by more than this share (0: any gain; ties keep the fit as it is)
KINEMATIC_HOLDOUT_GAIN = 0.0


#: the held-back heading criterion compares field directions this far apart in time, carried into one frame by the
#: gyro: long enough for a hand-held sensor to turn through tens of degrees, so that a calibration error is no longer
#: the same in both readings (at 0.1-0.3 s the BROAD tuning trials' magnetometer noise hid it: broad_01, input vs
#: sphere 1.77 vs 2.06 deg at 0.3 s, 2.35 vs 3.56 at 1 s), short enough that the gyro's own error stays small
#: (a 0.005 rad/s bias turns 0.3 deg in 1 s, and the same for every calibration compared)
PAIR_INTERVAL_S = 1.0
#: held-back pairs evaluated at most (evenly spaced): the standard error of an RMS over 1e5 pairs is ~0.2 %
PAIR_MAX_POINTS = 100_000
#: a sample interval this many times the median breaks the gyro integration (a gap, a thinned recording): no pair
#: spans it
_GAP_FACTOR = 1.5
#: ``gyro_agreement`` judges at most this many rows: a longer recording in contiguous blocks of
#: ``AGREEMENT_BLOCK_S`` spread evenly over it (a representative sample's 250-row blocks are shorter than a pair at
#: 250 Hz and above: no pair, no check; reviewer2's 500 Hz mirrored recording was accepted so)
AGREEMENT_MAX_ROWS = 100_000
#: ... each block this long (s): many pairs ``PAIR_INTERVAL_S`` apart inside it
AGREEMENT_BLOCK_S = 20.0
#: ``gyro_agreement`` removes the gyro's constant bias, fitted jointly over its pairs, up to this size (rad/s, 2.9
#: deg/s: a MEMS gyro's is 0.5-2 deg/s). Capped so that no bias passes for a wrong input: under a steady turn at
#: omega a gyro read 57 times too small looks like a bias of -omega, a mirrored axis like one of 2 omega, and a judged
#: recording's field turns at least conventions.GYRO_TURNED_MIN_DEG (10 deg) per 1-s pair, so omega >= 10 deg/s: the
#: cap leaves them shares of at least 1 - 2.9 / 10 = 0.71 and 2 - 0.29 = 1.7, above GYRO_SHARE_MAX (0.5)
GYRO_BIAS_MAX_RAD_S = 0.05
#: Gauss-Newton steps of the bias fit (each re-integrates the gyro): the pair residual is linear in the bias to
#: first order in bias x interval (0.1 rad), so the second step leaves a change well under the noise
_BIAS_STEPS = 2


def usable(rec: Recording) -> bool:
    return rec.gyro_rad_s is not None and rec.t_s is not None and bool(np.all(np.diff(rec.t_s) > 0))


def _gyro_and_time(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """The gyro and time of a recording ``usable`` accepted."""
    if rec.gyro_rad_s is None or rec.t_s is None:
        raise ValueError("the kinematic criterion needs a gyro and time stamps (see usable)")
    return rec.gyro_rad_s, rec.t_s


def held_back_cost(rec: Recording, calibrated_test: np.ndarray, test: np.ndarray) -> float:
    """Held-back kinematic cost of calibrated samples (all rows given, ``test`` selects the held-back ones), each
    with its own rotation and gyro bias fitted on the training rows: a maker's calibration that already holds the
    mounting rotation is compared with a sensor-frame fit that does not on what the rotation cannot mend."""
    gyro, t = _gyro_and_time(rec)
    k = kinematic_rotation(calibrated_test, gyro, t, ~test)
    if k is None:
        return float("nan")
    return kinematic_cost(calibrated_test, gyro, t, test, k.theta_rad, k.gyro_bias_rad_s)


@dataclass(frozen=True)
class GyroFrame:
    """The held-back samples carried into one frame by the gyro: ``rows`` (indices into the recording), ``R``
    (rotation matrices, body to the integrated frame, one per row) and the pairs (positions in ``rows``) compared."""

    rows: np.ndarray
    R: np.ndarray
    first: np.ndarray
    second: np.ndarray


#: ``_cumulative_product``'s block: products inside blocks one position at a time across all blocks, then the
#: blocks' own prefix: about 2 matrix products a row instead of log2(n) (17 at 1e5 rows)
_SCAN_BLOCK = 32


def _prefix_scan(R: np.ndarray) -> np.ndarray:
    """R_0 R_1 ... R_i for every i, in place: log2(n) vectorised passes (Hillis-Steele)."""
    shift = 1
    while shift < len(R):
        R[shift:] = R[:-shift] @ R[shift:]
        shift *= 2
    return R


def _cumulative_product(steps: np.ndarray) -> np.ndarray:
    """R_0 R_1 ... R_i for every i (matrices, not quaternions: geometry.slerp's products import scipy.spatial,
    which calibrate's start-up leaves out): within blocks of ``_SCAN_BLOCK``, then each block carried by the product
    of the blocks before it."""
    n = len(steps)
    if n <= 2 * _SCAN_BLOCK:
        return _prefix_scan(steps.copy())
    m = -(-n // _SCAN_BLOCK)
    pad = np.broadcast_to(np.eye(3), (m * _SCAN_BLOCK - n, 3, 3))
    S = np.concatenate([steps, pad]).reshape(m, _SCAN_BLOCK, 3, 3)
    for j in range(1, _SCAN_BLOCK):
        S[:, j] = S[:, j - 1] @ S[:, j]
    before = _prefix_scan(S[:, -1].copy())
    S[1:] = before[:-1, None] @ S[1:]
    return S.reshape(-1, 3, 3)[:n]


def _steps(rec: Recording, rows: np.ndarray, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(ok, rotation vector) of the midpoint-rate step from each of ``rows[:-stride]`` to the row ``stride`` on. A
    step is integrated only where each one-row step inside it joins consecutive recording rows (both held back),
    close in time, with finite gyro readings; elsewhere it is zero and not ok."""
    gyro, t = _gyro_and_time(rec)
    dt_all = np.diff(t)
    one = (np.diff(rows) == 1) & (dt_all[rows[:-1]] <= _GAP_FACTOR * float(np.median(dt_all))) & \
        np.all(np.isfinite(gyro[rows[:-1]]), axis=1) & np.all(np.isfinite(gyro[rows[1:]]), axis=1)
    ok = one[:one.size - stride + 1].copy()
    for j in range(1, stride):
        ok &= one[j:j + ok.size]
    rate = 0.5 * (gyro[rows[:-stride]] + gyro[rows[stride:]])
    angle = np.where(ok[:, None], rate * (t[rows[stride:]] - t[rows[:-stride]])[:, None], 0.0)
    return ok, angle


def gyro_frame(rec: Recording, test: np.ndarray, interval_s: float = PAIR_INTERVAL_S) -> GyroFrame | None:
    """The held-back rows ``test`` integrated by the gyro (midpoint rate between successive samples), and the pairs
    ``interval_s`` apart that no gap, block edge or missing value separates; None with fewer than 50 pairs."""
    _, t = _gyro_and_time(rec)
    rows = np.flatnonzero(test)
    if rows.size < 3:
        return None
    k = max(1, int(round(interval_s / float(np.median(np.diff(t))))))
    step_ok, angle = _steps(rec, rows)
    breaks = np.concatenate([[0], np.cumsum(~step_ok)])   # pairs must lie within one unbroken run
    first = np.arange(rows.size - k)
    first = first[breaks[first] == breaks[first + k]]
    first = first[::max(1, math.ceil(first.size / PAIR_MAX_POINTS))]
    if first.size < 50:   # before the rotations are integrated (held-back blocks shorter than a pair: none)
        return None
    R = np.concatenate([np.eye(3)[None], _cumulative_product(matrix_from_rotation_vector(angle))])
    return GyroFrame(rows, R, first, first + k)


def pair_steps(frame: GyroFrame) -> int:
    """The gyro's sample steps each pair spans."""
    return int(frame.second[0] - frame.first[0])


def integration_change(rec: Recording, frame: GyroFrame, field_body: np.ndarray) -> float:
    """How far (RMS deg) a held-back pair's field direction (``field_body``: a calibrated field of ``frame.rows``)
    moves when the gyro is integrated on every other sample instead of every one: an estimate from the gyro itself
    of the criterion's floor, the same for every calibration. Pairs of 2 (k // 2) steps (k: ``pair_steps``; 2
    where k = 1). Where the samples resolve the motion, the rule's error over a fixed interval is second order in
    the step, so the fine integration's own error is a third of this change (Richardson); where the gyro's samples
    are themselves averages over neighbouring samples (the simulator's central differences), the change is about
    the floor itself (the noise-free true field's ``pair_cost``): on simulate's full sphere 0.50-0.52 vs 0.50-0.51
    deg at 67 Hz, 2.1-2.3 vs 2.1-2.4 at N=1000 (8.3 Hz), 7.0-7.8 vs 9.0-10.2 at N=300 (2.5 Hz); tilt at N=1000
    0.06-0.07 vs 0.06-0.07. NaN with fewer than 50 such pairs."""
    n = frame.rows.size
    m = max(1, pair_steps(frame) // 2)
    ok2, angle2 = _steps(rec, frame.rows, 2)
    C = matrix_from_rotation_vector(angle2)
    a = frame.first[frame.first + 2 * m <= n - 1]
    coarse = np.empty((a.size, 3, 3))
    valid = np.zeros(a.size, dtype=bool)
    for par in (0, 1):   # the every-other-sample chains starting on an even and on an odd row
        P = np.concatenate([np.eye(3)[None], _cumulative_product(C[par::2])])
        bad = np.concatenate([[0], np.cumsum(~ok2[par::2])])
        sel = np.flatnonzero(a % 2 == par)
        j = (a[sel] - par) // 2
        coarse[sel] = np.einsum("nji,njk->nik", P[j], P[j + m])
        valid[sel] = bad[j] == bad[j + m]
    a, coarse = a[valid], coarse[valid]
    fine = np.einsum("nji,njk->nik", frame.R[a], frame.R[a + 2 * m])
    b = np.asarray(field_body, dtype=np.float64)[a + 2 * m]
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.einsum("nij,nj->ni", fine - coarse, b / np.linalg.norm(b, axis=1, keepdims=True))
    return _rms_angle_deg(d)


def _rms_angle_deg(d: np.ndarray) -> float:
    """RMS angle (deg) of chords between unit vectors (rows of ``d``); NaN with fewer than 50 finite ones."""
    d = d[np.all(np.isfinite(d), axis=1)]
    if d.shape[0] < 50:
        return float("nan")
    # chord to angle: |u1 - u2| = 2 sin(angle / 2)
    return float(np.degrees(np.sqrt(np.mean(4 * np.arcsin(np.clip(0.5 * np.linalg.norm(d, axis=1), 0, 1)) ** 2))))


def pair_cost(frame: GyroFrame, field_body: np.ndarray) -> float:
    """RMS angle (deg) between the field directions of the held-back pairs in the gyro-integrated frame
    (``field_body``: the calibrated field of ``frame.rows``). A constant world field keeps one direction there; a
    calibration whose directions are wrong by an error that changes as the sensor turns does not, so this ranks
    calibrations by heading, and unlike the differential residual it is not buried in the magnetometer's noise
    divided by the sample interval (BROAD: 0.7 uT per axis at 70 Hz is ~0.7 rad/s of d u / dt)."""
    b = np.asarray(field_body, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.einsum("nij,nj->ni", frame.R, b / np.linalg.norm(b, axis=1, keepdims=True))
    return _rms_angle_deg(u[frame.first] - u[frame.second])


def gyro_agreement(rec: Recording, field_body: np.ndarray) -> dict | None:
    """How well the gyro explains how the calibrated field (``field_body``, every row of ``rec``) turns in the body:
    on pairs ``PAIR_INTERVAL_S`` apart over the whole recording, ``residual_deg`` (``pair_cost``: the field
    directions carried into one frame by the gyro, its constant bias removed: ``gyro_bias_rad_s``) against
    ``turned_deg`` (the same pairs without the gyro: how far the field turns in the body). ``share`` = residual /
    turned is about 0 where the gyro and the magnetometer agree, about 1 where the gyro says the body did not turn (a
    rad/s gyro read as deg/s), above 1 where it turns the other way (a mirrored axis). ``residual_units_deg``: the
    residual with the gyro rescaled by the deg/s <-> rad/s factor that lowers it; ``residual_mapped_deg``: with the
    field read by the mirror that lowers it; each alternative with its own bias fitted (the same treatment). None
    without a usable gyro or 50 pairs. A recording over ``AGREEMENT_MAX_ROWS`` rows is judged on contiguous blocks of
    ``AGREEMENT_BLOCK_S`` spread over it (``agreement_rows``)."""
    if not usable(rec):
        return None
    every = agreement_rows(rec)
    raw = gyro_frame(rec, every)
    if raw is None:
        return None
    b = np.asarray(field_body, dtype=np.float64)[raw.rows]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = b / np.linalg.norm(b, axis=1, keepdims=True)
    turned = _rms_angle_deg(u[raw.first] - u[raw.second])
    bias, residual = _without_bias(rec, every, raw, b)
    gyro, _ = _gyro_and_time(rec)
    rescaled = {}
    for factor in (math.degrees(1.0), math.radians(1.0)):
        scaled = replace(rec, gyro_rad_s=gyro * factor)
        other = gyro_frame(scaled, every)
        rescaled[factor] = _without_bias(scaled, every, other, b)[1] if other is not None else float("nan")
    factor = min(rescaled, key=lambda f: rescaled[f] if math.isfinite(rescaled[f]) else math.inf)
    # the mirror is chosen on the gyro as read (one integration for all 24), then given its own bias
    mapped = {axes: pair_cost(raw, b @ Q) for axes, Q in _MIRRORS.items()}
    axes = min(mapped, key=lambda a: mapped[a] if math.isfinite(mapped[a]) else math.inf)
    return {"residual_deg": residual, "turned_deg": turned,
            "share": residual / turned if turned > 0 else float("nan"),
            "residual_units_deg": rescaled[factor], "units_factor": factor,
            "residual_mapped_deg": _without_bias(rec, every, raw, b @ _MIRRORS[axes])[1], "mapped_axes": axes,
            "mapped_axes_turned": _name(-_MIRRORS[axes]), "gyro_bias_rad_s": bias.tolist(),
            "residual_as_read_deg": pair_cost(raw, b), "pair_interval_s": PAIR_INTERVAL_S,
            "pair_steps": pair_steps(raw)}


def _without_bias(rec: Recording, every: np.ndarray, frame: GyroFrame, b: np.ndarray) -> tuple[np.ndarray, float]:
    """(bias, ``pair_cost``) with the gyro's constant bias fitted on the pairs of ``frame`` (``every``'s, the gyro
    as read) and removed: Gauss-Newton on the pair chords, its size capped at ``GYRO_BIAS_MAX_RAD_S``. To first
    order a bias beta turns the integrated direction v_i = R_i u_i by v_i x (A_i beta), A_i = sum over the steps k
    before i of dt_k R_(k+1) (a rotation of step k's angle, carried into the integrated frame)."""
    gyro, _ = _gyro_and_time(rec)
    bias = np.zeros(3)
    current = frame
    for _ in range(_BIAS_STEPS):
        step = _bias_step(rec, current, b)
        if step is None:
            break
        bias = bias + step
        size = float(np.linalg.norm(bias))
        if size > GYRO_BIAS_MAX_RAD_S:
            bias *= GYRO_BIAS_MAX_RAD_S / size
        again = gyro_frame(replace(rec, gyro_rad_s=gyro - bias), every)
        if again is None:
            break
        current = again
    return bias, pair_cost(current, b)


def _bias_step(rec: Recording, frame: GyroFrame, b: np.ndarray) -> np.ndarray | None:
    """The Gauss-Newton step of the bias (``_without_bias``) from the gyro as ``rec`` holds it; None where the
    pairs cannot fix it (too few finite ones, or a rank-deficient system: all turns about one axis)."""
    _, t = _gyro_and_time(rec)
    ok, _ = _steps(rec, frame.rows)
    dt = np.where(ok, np.diff(t[frame.rows]), 0.0)
    A = np.concatenate([np.zeros((1, 3, 3)), np.cumsum(dt[:, None, None] * frame.R[1:], axis=0)])
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.einsum("nij,nj->ni", frame.R, b / np.linalg.norm(b, axis=1, keepdims=True))
    a, c = frame.first, frame.second
    J = np.einsum("nij,njk->nik", skew(v[a]), A[a]) - np.einsum("nij,njk->nik", skew(v[c]), A[c])
    d = v[a] - v[c]
    good = np.all(np.isfinite(d), axis=1) & np.all(np.isfinite(J), axis=(1, 2))
    if np.count_nonzero(good) < 50:
        return None
    step, _, rank, _ = np.linalg.lstsq(J[good].reshape(-1, 3), -d[good].reshape(-1), rcond=None)
    return step if rank == 3 else None


def gyro_axes_agreement(rec: Recording, field_body: np.ndarray) -> dict | None:
    """The gyro read by the mirror (``_MIRRORS``: two axes swapped or one negated) that best explains how the
    calibrated field turns: ``residual_gyro_mapped_deg`` (its own bias removed) and ``gyro_mapped_axes`` ("y,x,z":
    the gyro read as (g_y, g_x, g_z)). No magnetometer reading stands in for it: a mirrored gyro turns the body the
    other way, a mirror of the field only about other axes. Integrates the gyro once per mirror (24), so only where
    the gyro as read fails (``conventions.gyro_disagreement``). None without a usable gyro or 50 pairs."""
    if not usable(rec):
        return None
    every = agreement_rows(rec)
    gyro, _ = _gyro_and_time(rec)
    b = np.asarray(field_body, dtype=np.float64)
    best: tuple[float, str, Recording, GyroFrame] | None = None
    for axes, Q in _MIRRORS.items():
        mapped = replace(rec, gyro_rad_s=gyro @ Q)
        frame = gyro_frame(mapped, every)
        if frame is None:
            return None
        cost = pair_cost(frame, b[frame.rows])
        if math.isfinite(cost) and (best is None or cost < best[0]):
            best = (cost, axes, mapped, frame)   # only the best kept: each frame is n rotation matrices
    if best is None:
        return None
    _, axes, mapped, frame = best
    return {"residual_gyro_mapped_deg": _without_bias(mapped, every, frame, b[frame.rows])[1],
            "gyro_mapped_axes": axes}


def agreement_rows(rec: Recording) -> np.ndarray:
    """The rows ``gyro_agreement`` judges (a mask): every row up to ``AGREEMENT_MAX_ROWS``, else contiguous blocks
    of ``AGREEMENT_BLOCK_S`` (at least 2 pairs long) spread evenly over the recording, ``AGREEMENT_MAX_ROWS`` in
    all."""
    n = len(rec)
    rows = np.zeros(n, dtype=bool)
    if n <= AGREEMENT_MAX_ROWS:
        rows[:] = True
        return rows
    _, t = _gyro_and_time(rec)
    dt = float(np.median(np.diff(t)))
    block = int(min(AGREEMENT_MAX_ROWS, math.ceil(max(AGREEMENT_BLOCK_S, 2 * PAIR_INTERVAL_S) / dt) if dt > 0 else n))
    count = max(1, AGREEMENT_MAX_ROWS // max(block, 1))
    for start in np.linspace(0, n - block, count).astype(int):
        rows[start:start + block] = True
    return rows


def _name(Q: np.ndarray) -> str:
    """A signed permutation by the axes it reads the field as: "y,x,z" is u = (b_y, b_x, b_z) (row-wise b @ Q)."""
    return describe_axes(Q.T)


def _mirrors() -> dict[str, np.ndarray]:
    """The 24 signed permutations Q with det -1 (two axes swapped, an axis negated: mirrored), by ``_name``. To the
    gyro each is the same as -Q, a rotation (det +1): a field and its negation turn alike (``gyro_disagreement``
    offers the mirror only)."""
    return {_name(m.T): m.T for m in signed_permutations(-1)}


_MIRRORS = _mirrors()


def training_rotation(rec: Recording, calibrate: Callable[[np.ndarray], np.ndarray], train: np.ndarray,
                      max_points: int = LAG_MAX_POINTS) -> np.ndarray | None:
    """R (b_body = R^T b) of the gyro-measured rotation on the training rows where it is significant (the test
    ``rotation_check`` applies, without its held-back confirmation: the held-back rows are what it is judged on).
    ``calibrate(mag)``: the fit to score. Only the rows evaluated and their neighbours are calibrated (on 3e5 rows,
    calibrating all of them for each candidate was most of the choice's time)."""
    gyro, t = _gyro_and_time(rec)
    idx = np.flatnonzero(np.asarray(train, dtype=bool)[1:-1]) + 1
    idx = idx[::max(1, math.ceil(idx.size / max_points))]
    # each evaluated row with its two neighbours, as triplets: central differences stay inside a triplet
    rows = (idx[:, None] + np.arange(-1, 2)[None, :]).ravel()
    middle = np.zeros(rows.size, dtype=bool)
    middle[1::3] = True
    k = kinematic_rotation(calibrate(rec.mag[rows]), gyro[rows], t[rows], middle)
    if k is None:
        return None
    try:
        m2 = float(k.theta_rad @ np.linalg.solve(k.covariance, k.theta_rad))
    except np.linalg.LinAlgError:
        return None
    return matrix_from_rotation_vector(k.theta_rad) if m2 > KINEMATIC_ROTATION_CHI2 else None


def rotation_check(rec: Recording, fit: FitResult) -> dict:
    """The kinematic rotation of a sensor-frame fit: estimated on all samples, validated on held-back blocks (the
    rotation fitted on the training blocks must lower the kinematic cost of the held-back ones), significant.
    Returns the figures, with ``apply`` and, when applied, ``theta_rad`` / ``covariance`` of the rotation."""
    b = fit.calibrated(rec.mag)
    gyro, t = _gyro_and_time(rec)
    every = kinematic_rotation(b, gyro, t)
    if every is None:
        return {"apply": False, "why": "too little fast rotation for the gyro to measure it"}
    theta, cov = every.theta_rad, every.covariance
    try:
        m2 = float(theta @ np.linalg.solve(cov, theta))
    except np.linalg.LinAlgError:
        m2 = 0.0
    out = {"rotation_deg": float(np.degrees(np.linalg.norm(theta))),
           "rotation_vector_deg": np.degrees(theta).tolist(),
           "rotation_std_deg": np.degrees(np.sqrt(np.clip(np.diag(cov), 0, None))).tolist(),
           "mahalanobis2": m2, "n_fast": every.n, "theta_rad": theta, "covariance": cov}
    test = held_back_rows(len(rec))
    train = kinematic_rotation(b, gyro, t, ~test)
    without = kinematic_rotation(b, gyro, t, ~test, with_rotation=False)
    if train is None or without is None:
        return {**out, "apply": False, "why": "too little fast rotation in the training blocks"}
    with_rot = kinematic_cost(b, gyro, t, test, train.theta_rad, train.gyro_bias_rad_s)
    no_rot = kinematic_cost(b, gyro, t, test, np.zeros(3), without.gyro_bias_rad_s)
    gain = 1.0 - with_rot / no_rot if no_rot > 0 else 0.0
    out.update({"holdout_cost_with": with_rot, "holdout_cost_without": no_rot, "holdout_gain": gain})
    if not gain > KINEMATIC_HOLDOUT_GAIN:
        return {**out, "apply": False, "why": "held-back samples do not confirm it"}
    if not m2 > KINEMATIC_ROTATION_CHI2:
        return {**out, "apply": False, "why": f"not significant (Mahalanobis^2 {m2:.3g} <= {KINEMATIC_ROTATION_CHI2})"}
    return {**out, "apply": True, "why": ""}


def rotated_fit(fit: FitResult, theta_rad: np.ndarray, cov_theta: np.ndarray) -> FitResult:
    """The fit with the gyro-measured rotation applied: W' = R^T W (the body field from the magnetometer's), its
    covariance widened by the rotation's own (dW' = -[d theta]x W', independent of the fit's parameters)."""
    R = matrix_from_rotation_vector(theta_rad)
    W = R.T @ fit.matrix
    cov = None
    if fit.covariance is not None:
        J = np.zeros((12, 3))
        for k in range(3):
            J[3:, k] = (-skew(np.eye(3)[k]) @ W).ravel()
        rot = np.zeros((12, 12))
        rot[:, :] = J @ cov_theta @ J.T
        T = np.eye(12)
        T[3:, 3:] = np.kron(R.T, np.eye(3))   # vec_row(R^T W) = (R^T kron I) vec_row(W)
        cov = T @ fit.covariance @ T.T + rot
    return replace(fit, matrix=W, covariance=cov, frame=Frame.ACCELEROMETER)


def note(check: dict) -> str:
    deg = ", ".join(f"{v:+.2f}" for v in check["rotation_vector_deg"])
    std = ", ".join(f"{v:.2f}" for v in check["rotation_std_deg"])
    if check["apply"]:
        return (f"auto: the gyro measures a {check['rotation_deg']:.2f} deg rotation between the magnetometer's axes "
                f"and the gyro's (rotation vector {deg} +- {std} deg, confirmed on held-back samples); it is applied, "
                "taking the gyro's axes as the body's (the accelerometer's: one IMU chip), and its uncertainty is in "
                "the predicted heading error")
    return f"the gyro's measure of the magnetometer-to-body rotation ({deg} +- {std} deg) is not used: {check['why']}"


def public(check: dict) -> dict:
    """The check's figures for quality (plain numbers)."""
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in check.items()
            if k not in ("theta_rad", "covariance")}


__all__ = ["KINEMATIC_ROTATION_CHI2", "KINEMATIC_HOLDOUT_GAIN", "PAIR_INTERVAL_S", "PAIR_MAX_POINTS",
           "AGREEMENT_MAX_ROWS", "AGREEMENT_BLOCK_S", "GYRO_BIAS_MAX_RAD_S", "GyroFrame", "usable", "held_back_cost", "gyro_frame",
           "gyro_agreement", "gyro_axes_agreement", "agreement_rows", "pair_steps", "integration_change", "pair_cost",
           "training_rotation", "rotation_check", "rotated_fit", "note", "public"]

