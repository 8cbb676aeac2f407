"""The magnetometer's time lag behind the gyro/accelerometer, from the kinematics of a constant world field.

For a constant world vector seen in a rotating body, d b / dt = -omega x b. If the magnetometer's sample at t shows
the field of the attitude at t + lag, that relation holds best with the gyro shifted by the lag. On real boards the
magnetometer is often read late (BROAD trials: 9-12 ms, i.e. most of a 70 Hz sample, benchmarks/real/DIAGNOSIS.md);
while turning at 2 rad/s 10 ms tilts the field by 1.1 deg against gravity, which is as large as the mounting rotation
the joint fit estimates, and it moves the heading as much.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: the gyro is shifted by up to this many samples either way; a minimum at the edge is not a lag estimate
MAX_LAG_SAMPLES = 8
#: only samples turning faster than this (rad/s) carry timing information above the noise of d b / dt
LAG_MIN_RATE_RAD_S = 0.5
#: evaluation points of the kinematic cost at most (evenly spaced): 1e5 give a standard error of ~0.01 sample on
#: hand-held motion, far below the quarter sample the pipeline acts on
LAG_MAX_POINTS = 100_000


@dataclass(frozen=True)
class LagEstimate:
    """The kinematic lag estimate: ``lag_s`` (negative = the magnetometer is late), its standard error ``std_s``
    and the number of fast-turning samples it rests on (NaN / 0 when it could not be estimated)."""

    lag_s: float
    std_s: float
    n_fast: int


def kinematic_lag(field_body: np.ndarray, gyro_rad_s: np.ndarray, t_s: np.ndarray,
                  max_lag: int = MAX_LAG_SAMPLES, min_rate_rad_s: float = LAG_MIN_RATE_RAD_S) -> LagEstimate:
    """Time lag of a body-frame vector of a constant world field (the calibrated magnetometer) behind the gyro.

    The gyro is shifted by -max_lag..max_lag samples; the shift with the smallest mean residual c(k) of
    d b / dt + omega x b (central differences, samples turning faster than ``min_rate_rad_s``) is refined by a
    parabola c0 + a (k - k0)^2 through its neighbours. The residual is linear in a small timing error, so its
    least-squares standard error is sqrt(c0 / (a N)) samples for N white residuals (an optimistic figure for
    correlated ones: judge significance with a margin). NaN when too few samples turn fast enough, or when the
    best shift is at the edge of the searched range.
    """
    none = LagEstimate(float("nan"), float("nan"), 0)
    b = np.asarray(field_body, dtype=np.float64)
    w_all = np.asarray(gyro_rad_s, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    if b.shape[0] < 2 * max_lag + 3 or not np.all(np.diff(t) > 0):
        return none
    dt = float(np.median(np.diff(t)))
    # evaluation points: every sample whose neighbours and shifted gyro exist, evenly thinned to at most
    # LAG_MAX_POINTS (each point uses its own neighbours, so thinning loses nothing but count)
    idx = np.arange(max_lag + 1, b.shape[0] - max_lag - 1)
    idx = idx[::max(1, math.ceil(idx.size / LAG_MAX_POINTS))]
    db = (b[idx + 1] - b[idx - 1]) / (t[idx + 1] - t[idx - 1])[:, None]
    mid = b[idx]
    finite = np.all(np.isfinite(db), axis=1)
    cost = np.full(2 * max_lag + 1, np.nan)
    count = np.zeros(2 * max_lag + 1, dtype=int)
    for i, k in enumerate(range(-max_lag, max_lag + 1)):   # 17 shifts, each vectorised over the points
        w = w_all[idx + k]
        m = finite & (np.linalg.norm(w, axis=1) > min_rate_rad_s) & np.all(np.isfinite(w), axis=1)
        count[i] = int(m.sum())
        if count[i] >= 10:
            cost[i] = float(np.mean(np.sum((db[m] + np.cross(w[m], mid[m])) ** 2, axis=1)))
    if not np.all(np.isfinite(cost)):
        return none
    i = int(np.argmin(cost))
    if i in (0, cost.size - 1):
        return none
    curvature = cost[i - 1] - 2 * cost[i] + cost[i + 1]
    if not curvature > 0:
        return none
    frac = 0.5 * (cost[i - 1] - cost[i + 1]) / curvature
    std_samples = math.sqrt(max(cost[i], 0.0) / (0.5 * curvature * count[i]))
    return LagEstimate(float((i - max_lag + frac) * dt), float(std_samples * dt), int(count[i]))


def kinematic_lag_s(field_body: np.ndarray, gyro_rad_s: np.ndarray, t_s: np.ndarray,
                    max_lag: int = MAX_LAG_SAMPLES, min_rate_rad_s: float = LAG_MIN_RATE_RAD_S) -> float:
    """``kinematic_lag(...).lag_s``: the lag alone (s; negative = the vector's sample at t shows the attitude at
    t - |lag|)."""
    return kinematic_lag(field_body, gyro_rad_s, t_s, max_lag, min_rate_rad_s).lag_s


def shift_in_time(values: np.ndarray, t_s: np.ndarray, lag_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``values`` (N, k) resampled at t - lag (linear interpolation), i.e. what they would read at the instant
    of the other sensors if they lag by ``lag_s`` (negative = late); and the mask of the samples whose resampled
    time lies inside the recording (the others would be extrapolated and are to be dropped)."""
    v = np.asarray(values, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    at = t - lag_s
    inside = (at >= t[0]) & (at <= t[-1])
    out = np.column_stack([np.interp(at, t, v[:, i]) for i in range(v.shape[1])])
    return out, inside


__all__ = ["MAX_LAG_SAMPLES", "LAG_MIN_RATE_RAD_S", "LAG_MAX_POINTS", "LagEstimate", "kinematic_lag", "kinematic_lag_s", "shift_in_time"]
