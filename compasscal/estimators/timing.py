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

from ..core.arrays import median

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
    first, stop = max_lag + 1, b.shape[0] - max_lag - 1
    step = max(1, math.ceil((stop - first) / LAG_MAX_POINTS))
    idx = slice(first, stop, step)          # the points as a strided view; shifted by k, the gyro's is one too
    db = (b[first + 1:stop + 1:step] - b[first - 1:stop - 1:step]) / \
        (t[first + 1:stop + 1:step] - t[first - 1:stop - 1:step])[:, None]
    mid = b[idx]
    finite = np.all(np.isfinite(db), axis=1)
    # each row's |omega| and finiteness once (np.linalg.norm's figures), the cross product by columns (np.cross's
    # a1 b2 - a2 b1): every shift's cost as before to the bit, without 17 masked copies of the points
    wT = np.ascontiguousarray(w_all.T)
    rate = np.sqrt((wT[0] * wT[0] + wT[1] * wT[1]) + wT[2] * wT[2])   # a row's sum of 3, in numpy's order
    usable = (rate > min_rate_rad_s) & np.isfinite(wT[0]) & np.isfinite(wT[1]) & np.isfinite(wT[2])
    m0, m1, m2 = (np.ascontiguousarray(mid[:, j]) for j in range(3))
    d0, d1, d2 = (np.ascontiguousarray(db[:, j]) for j in range(3))
    cost = np.full(2 * max_lag + 1, np.nan)
    count = np.zeros(2 * max_lag + 1, dtype=int)
    for i, k in enumerate(range(-max_lag, max_lag + 1)):   # 17 shifts, each vectorised over the points
        sk = slice(first + k, stop + k, step)
        w0, w1, w2 = wT[0, sk], wT[1, sk], wT[2, sk]
        m = finite & usable[sk]
        count[i] = int(m.sum())
        if count[i] >= 10:
            e0 = d0 + (w1 * m2 - w2 * m1)
            e1 = d1 + (w2 * m0 - w0 * m2)
            e2 = d2 + (w0 * m1 - w1 * m0)
            cost[i] = float(np.mean(((e0 * e0 + e1 * e1) + e2 * e2)[m]))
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


@dataclass(frozen=True)
class KinematicRotation:
    """The rotation of the gyro's axes into the magnetometer's, from d u / dt = -(R omega) x u (u = b / |b|).

    ``theta_rad``: its rotation vector (small angle: R = I + [theta]x); ``covariance``: 3x3 (rad^2), widened for the
    residuals' correlation in time; ``gyro_bias_rad_s``: the gyro bias fitted with it; ``cost``: mean squared
    residual (rad/s)^2; ``n``: the fast-turning samples it rests on."""

    theta_rad: np.ndarray
    covariance: np.ndarray
    gyro_bias_rad_s: np.ndarray
    cost: float
    n: int


def _kinematic_rows(field_body: np.ndarray, gyro_rad_s: np.ndarray, t_s: np.ndarray, rows: np.ndarray | None,
                    min_rate_rad_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(residual at theta = 0 and no bias (n, 3), its Jacobian in (theta, bias) (n, 3, 6), the sample index) on the
    fast-turning samples of ``rows`` (central differences: each sample needs both neighbours)."""
    b = np.asarray(field_body, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = b / np.linalg.norm(b, axis=1, keepdims=True)
    w = np.asarray(gyro_rad_s, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    idx = np.arange(1, b.shape[0] - 1)
    if rows is not None:
        idx = idx[np.asarray(rows, dtype=bool)[1:-1]]
    idx = idx[::max(1, math.ceil(idx.size / LAG_MAX_POINTS))]
    du = (u[idx + 1] - u[idx - 1]) / (t[idx + 1] - t[idx - 1])[:, None]
    um, wm = u[idx], w[idx]
    ok = np.all(np.isfinite(du), 1) & np.all(np.isfinite(um), 1) & np.all(np.isfinite(wm), 1) & \
        (np.linalg.norm(wm, axis=1) > min_rate_rad_s)
    du, um, wm, idx = du[ok], um[ok], wm[ok], idx[ok]
    r0 = du + np.cross(wm, um)
    # with omega_mag = (I + [theta]x)(omega - bias): r = r0 + [u]x [omega]x theta + [u]x bias (first order)
    ux = _skew_rows(um)
    A = np.concatenate([ux @ _skew_rows(wm), ux], axis=2)
    return r0, A, idx


def _skew_rows(v: np.ndarray) -> np.ndarray:
    out = np.zeros((v.shape[0], 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return out


def kinematic_rotation(field_body: np.ndarray, gyro_rad_s: np.ndarray, t_s: np.ndarray,
                       rows: np.ndarray | None = None, *, with_rotation: bool = True,
                       min_rate_rad_s: float = LAG_MIN_RATE_RAD_S) -> KinematicRotation | None:
    """Least-squares rotation (and gyro bias) between the gyro and the calibrated magnetometer (``rows``: a mask of
    the samples to use); ``with_rotation=False`` fits the bias alone (theta = 0). None with fewer than 50 fast
    samples. A constant world field seen in a rotating body obeys d u / dt = -omega x u in the magnetometer's own
    axes, so a gyro whose axes are turned against the magnetometer's leaves a residual linear in that rotation."""
    r0, A, idx = _kinematic_rows(field_body, gyro_rad_s, t_s, rows, min_rate_rad_s)
    if idx.size < 50:
        return None
    cols = slice(0, 6) if with_rotation else slice(3, 6)
    J = A[:, :, cols].reshape(-1, A[:, :, cols].shape[2])
    y = -r0.reshape(-1)
    N = J.T @ J
    try:
        x = np.linalg.solve(N, J.T @ y)
        N_inv = np.linalg.inv(N)
    except np.linalg.LinAlgError:
        return None
    res = (y - J @ x).reshape(-1, 3)
    cost = float(np.mean(np.sum(res ** 2, axis=1)))
    # residuals correlated in time carry fewer independent samples: widen by (1 + rho) / (1 - rho)
    flat = res - res.mean(axis=0)
    den = float(np.sum(flat * flat))
    rho = float(np.clip(np.sum(flat[1:] * flat[:-1]) / den, 0.0, 0.95)) if den > 0 else 0.0
    sigma2 = float(np.sum(res ** 2) / max(y.size - x.size, 1))
    cov = sigma2 * N_inv * (1 + rho) / (1 - rho)
    theta = x[:3] if with_rotation else np.zeros(3)
    cov_theta = cov[:3, :3] if with_rotation else np.zeros((3, 3))
    bias = x[3:] if with_rotation else x
    return KinematicRotation(theta, cov_theta, bias, cost, int(idx.size))


def kinematic_cost(field_body: np.ndarray, gyro_rad_s: np.ndarray, t_s: np.ndarray, rows: np.ndarray | None,
                   theta_rad: np.ndarray, gyro_bias_rad_s: np.ndarray,
                   min_rate_rad_s: float = LAG_MIN_RATE_RAD_S) -> float:
    """Mean squared kinematic residual ((rad/s)^2) of ``rows`` with a given rotation and gyro bias: a held-back
    criterion that ranks calibrations by how well their field *directions* follow the gyro, i.e. by heading."""
    r0, A, idx = _kinematic_rows(field_body, gyro_rad_s, t_s, rows, min_rate_rad_s)
    if idx.size == 0:
        return float("nan")
    r = r0 + A @ np.concatenate([theta_rad, gyro_bias_rad_s])
    return float(np.mean(np.sum(r ** 2, axis=1)))


#: smoothing window (s) of the derivative-matching lag estimate: a box filter this long on both series before
#: differencing. Shorter windows leave the logged attitude's white noise in the derivative, and its variance then
#: depends on where between two attitude samples the shifted time falls, which pulls the estimate to odd multiples
#: of half a sample (simulated flights, 50 Hz, 0.3 deg noise: 0.4 s gave 30/30/50/-10 ms for true 32/26/13/4 ms;
#: 1.0 s gives 30/29/10/9)
DERIVATIVE_LAG_WINDOW_S = 1.0
#: half-baseline (s) of the central difference of the smoothed series
DERIVATIVE_LAG_STEP_S = 0.2
#: instants the derivative match is evaluated at, at most (evenly spaced): the smoothed series vary over seconds,
#: so 20,000 instants (a 1-hour flight at 100 Hz: one in 18) lose nothing but time
DERIVATIVE_LAG_MAX_POINTS = 20_000
#: instants whose lags are evaluated together (81 lags x 256 instants: ~20,000 look-ups in a few seconds of samples)
_DERIVATIVE_LAG_CHUNK = 256


def _box(t: np.ndarray, v: np.ndarray, window_s: float) -> np.ndarray:
    """Centred moving average over about ``window_s`` (NaN where the window does not fit)."""
    n = max(1, int(round(window_s / median(np.diff(t)))) | 1)
    out = np.full(v.shape, np.nan)
    if v.shape[0] < n:
        return out
    c = np.cumsum(np.vstack([np.zeros((1, v.shape[1])), v]), axis=0)
    h = n // 2
    out[h:v.shape[0] - h] = (c[n:] - c[:-n]) / n
    return out


class _Interpolant:
    """``np.interp`` of every column of ``values`` (N, k) against ``t`` at once, to the bit: one search for all
    columns instead of one per column, and the segment slopes ``np.interp`` would form per call made once (the
    derivative match evaluates 81 lags x 2 instants x 3 components; issue 23)."""

    def __init__(self, t: np.ndarray, values: np.ndarray) -> None:
        self.t, self.values = t, np.ascontiguousarray(values)
        with np.errstate(divide="ignore", invalid="ignore"):
            self.slopes = np.diff(self.values, axis=0) / np.diff(t)[:, None]
        # the same by component, each contiguous (``columns``): gathers from 1-D arrays are ~2x faster than rows'
        self._slopes_by_column = np.ascontiguousarray(self.slopes.T)
        self._values_by_column = np.ascontiguousarray(self.values.T)

    def window(self, x_min: float, x_max: float) -> tuple[int, int]:
        """Sample indices a, b such that every x in [x_min, x_max] is found among t[a:b] (``__call__``)."""
        a = max(int(np.searchsorted(self.t, x_min, side="right")) - 1, 0)
        return a, int(np.searchsorted(self.t, x_max, side="right")) + 1

    def __call__(self, x: np.ndarray, window: tuple[int, int] | None = None) -> np.ndarray:
        """The values at ``x``; ``window``: the samples to search (``window``), the whole series by default."""
        a, b = (0, self.t.size) if window is None else window
        j = np.searchsorted(self.t[a:b], x, side="right") - 1 + a   # t[j] <= x < t[j + 1], as np.interp finds it
        inside = (j >= 0) & (j < self.t.size - 1)
        if not inside.all():                                   # np.interp's ends: the first and the last value
            k = np.clip(j, 0, self.t.size - 1)
            out = np.take(self.values, k, axis=0)
            out[inside] = self(x[inside], window)
            return out
        return np.take(self.slopes, j, axis=0) * (x - np.take(self.t, j))[:, None] + np.take(self.values, j, axis=0)

    def columns(self, x: np.ndarray, window: tuple[int, int] | None = None) -> np.ndarray:
        """``self(x, window).T`` (k, len(x)), contiguous: each component gathered from its own column and
        interpolated alone, with the same operations element by element (the same figures; issue 23)."""
        a, b = (0, self.t.size) if window is None else window
        j = np.searchsorted(self.t[a:b], x, side="right") - 1 + a
        if not ((j >= 0) & (j < self.t.size - 1)).all():         # np.interp's ends: as ``__call__`` takes them
            return np.ascontiguousarray(self(x, window).T)
        dx = x - np.take(self.t, j)
        out = np.empty((self.values.shape[1], x.size))
        for c, row in enumerate(out):
            np.multiply(np.take(self._slopes_by_column[c], j), dx, out=row)
            row += np.take(self._values_by_column[c], j)
        return out


def _slope(series: _Interpolant, at: np.ndarray, step_s: float, window: bool = False) -> np.ndarray:
    """Central-difference slope at ``at`` of the interpolated series, by component (k, len(at)) (``window``: search
    only the samples between the smallest and the largest of ``at``, give or take the step)."""
    span = series.window(float(np.min(at)) - step_s, float(np.max(at)) + step_s) if window else None
    d = series.columns(at + step_s, span)
    d -= series.columns(at - step_s, span)
    d /= 2 * step_s
    return d


class SmoothedReference:
    """The reference side of the derivative match (its box-smoothed series, and its slope at the last instants
    asked for), made once for every match against the same reference: the refits at the lag found match a newly
    calibrated series against the same logged attitude's field (``flight.lag.matched_lag``; issue 23). The same
    figures to the bit as smoothing it anew: the same arithmetic, done once."""

    def __init__(self, t_ref_s: np.ndarray, reference: np.ndarray, window_s: float = DERIVATIVE_LAG_WINDOW_S) -> None:
        self.window_s = window_s
        ref = _box(t_ref_s, np.asarray(reference, dtype=np.float64), window_s)
        self.ok = np.all(np.isfinite(ref), 1)
        self.t, self._values = t_ref_s[self.ok], ref[self.ok]
        self._series: _Interpolant | None = None
        self._last: tuple[np.ndarray, float, np.ndarray] | None = None

    def slope(self, at: np.ndarray, step_s: float) -> np.ndarray:
        """The smoothed reference's central-difference slope at ``at``, by component (k, len(at)) (the last answer
        again for the same instants and step)."""
        if self._last is not None and self._last[1] == step_s and np.array_equal(self._last[0], at):
            return self._last[2]
        if self._series is None:
            self._series = _Interpolant(self.t, self._values)
        d_ref = _slope(self._series, at, step_s)
        self._last = (at.copy(), step_s, d_ref)
        return d_ref


def derivative_squares(t_s: np.ndarray, measured: np.ndarray, t_ref_s: np.ndarray, reference: np.ndarray,
                       grid_s: np.ndarray, *, window_s: float = DERIVATIVE_LAG_WINDOW_S,
                       step_s: float = DERIVATIVE_LAG_STEP_S, span_s: float | None = None,
                       smoothed: SmoothedReference | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """The derivative match of two vector series' lag (> 0: ``measured`` at t shows ``reference`` at t - lag): their
    time derivatives, smoothed alike, compared at the reference's instants with ``measured`` shifted by each lag of
    ``grid_s``. Derivatives are blind to a constant rotation, offset or slow drift between the two (a mounting
    rotation, hard iron, a wandering EKF yaw), which a residual-based search confuses with the lag.

    Returns the instants and the squared derivative differences per lag and instant (grid, instants); None where
    too few instants remain. A lag's cost is their mean over the instants, its minimum over the grid the lag
    (``grid_minimum``); a subset's cost (a jackknife's) is the mean over its instants (``flight.lag.matched_lag``
    does both). ``span_s``: the largest lag the instants must leave room for (default the grid's): a search over
    part of a grid passes the whole grid's, so that it is evaluated at the same instants. ``smoothed``: the
    reference's ``SmoothedReference`` (of ``t_ref_s`` and ``reference``) where several matches share it."""
    meas = _box(t_s, np.asarray(measured, dtype=np.float64), window_s)
    if smoothed is None or smoothed.window_s != window_s:
        smoothed = SmoothedReference(t_ref_s, reference, window_s)
    ok_m = np.all(np.isfinite(meas), 1)
    if ok_m.sum() < 10 or smoothed.ok.sum() < 10:
        return None
    tm, tr = t_s[ok_m], smoothed.t
    margin = (float(np.max(np.abs(grid_s))) if span_s is None else span_s) + step_s
    # evaluated at the reference's own instants, the measured series shifted: the reference (an EKF attitude with
    # white noise) is then never interpolated at a lag-dependent point between its samples
    at = tr[(tr - margin >= max(tm[0], tr[0])) & (tr + margin <= min(tm[-1], tr[-1]))]
    if at.size < 10:
        return None
    at = at[::max(1, math.ceil(at.size / DERIVATIVE_LAG_MAX_POINTS))]
    d_ref = smoothed.slope(at, step_s)
    measured_series = _Interpolant(tm, meas[ok_m])               # once, not once per lag
    raise_by = _interpolation_noise(t_s, np.asarray(measured, dtype=np.float64), window_s, step_s)
    k = np.clip(np.searchsorted(tm, at, side="right") - 1, 0, tm.size - 2)
    step = tm[k + 1] - tm[k]
    offset = (at - tm[k]) / step
    # every lag of a few instants at a time: the samples those look up lie within a second of the instants and stay
    # in cache, where one lag of all instants at a time gathered from the whole series (issue 23: 1.0-1.5 s on a
    # 1-hour flight, the gathers rather than the arithmetic)
    # (the squared distances per lag and instant are kept, and each lag's mean taken over all instants at once:
    # the same figures to the bit)
    squares = np.empty((grid_s.size, at.size))
    for lo in range(0, at.size, _DERIVATIVE_LAG_CHUNK):
        hi = min(lo + _DERIVATIVE_LAG_CHUNK, at.size)
        shifted = (at[lo:hi][None, :] + grid_s[:, None]).ravel()
        d = _slope(measured_series, shifted, step_s, window=True).reshape(-1, grid_s.size, hi - lo)
        d -= d_ref[:, None, lo:hi]
        d *= d
        block = squares[:, lo:hi]
        block[...] = d[0]                                    # the sum over the components, in np.sum's order
        for j in range(1, d.shape[0]):
            block += d[j]
        if raise_by > 0:
            # the fraction between two samples, the sampling taken as even about each instant (its local step)
            # (x % 1.0 as x - floor(x): both the exact fraction rounded once, the same figure to the bit, and
            # floor is ~3x cheaper than numpy's float remainder)
            f = offset[lo:hi][None, :] + grid_s[:, None] / step[lo:hi][None, :]
            f -= np.floor(f)
            f *= 1.0 - f
            block += raise_by * f
    return at, squares


def _interpolation_noise(t_s: np.ndarray, measured: np.ndarray, window_s: float, step_s: float) -> float:
    """What the measured slope's white noise loses of its variance (summed over the components) at the middle of
    two samples, per f (1 - f) (f: the fraction between them), which the derivative match adds back. Linear
    interpolation at f lowers a series' noise variance by f (1 - f) E|d_{k+1} - d_k|^2; the slope of the n-sample
    box over a baseline 2 s changes from sample to sample by four samples' noise, E = 4 sigma^2 / (n 2 s)^2. sigma^2:
    ``white_noise_variance``. Without it the lag
    was pulled to odd multiples of half a sample (simulated flights, 50 Hz: 17 of 18 estimates within 4 ms of 10,
    30 or 50 ms)."""
    t = np.asarray(t_s, dtype=np.float64)
    if measured.shape[0] < 10:
        return 0.0
    sigma2 = white_noise_variance(t, measured)
    n = max(1, int(round(window_s / median(np.diff(t)))) | 1)
    return 4 * sigma2 / (n * 2 * step_s) ** 2


def white_noise_variance(t_s: np.ndarray, values: np.ndarray) -> float:
    """The white noise variance of a vector series (N, k; summed over the components) from each sample's
    difference from the line through its neighbours (variance sigma^2 (1 + a^2 + b^2), a and b the neighbours'
    weights; a smooth signal's is negligible), by the median (robust to spikes); 0 with fewer than 10 samples."""
    t = np.asarray(t_s, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if v.shape[0] < 10:
        return 0.0
    span = t[2:] - t[:-2]
    ok = span > 0
    a = np.where(ok, (t[2:] - t[1:-1]) / np.where(ok, span, 1.0), 0.5)
    b = 1 - a
    scale = 1 + a * a + b ** 2
    every = bool(ok.all())
    # each component from its own contiguous column, the same operations element by element as on the (N, k)
    # array (the same figures; ~2x faster, issue 23), and its median by core.arrays.median (np.median's figure to
    # the bit, ~3x faster than np.median along axis 0), summed in np.sum's order
    total = 0.0
    for column in np.ascontiguousarray(v.T):
        e = column[1:-1] - a * column[:-2]
        e -= b * column[2:]
        e *= e
        e /= scale
        total += median(e if every else e[ok])
    return float(total) / 0.4549    # the median of chi2(1) is 0.4549


def grid_minimum(grid_s: np.ndarray, costs: np.ndarray) -> tuple[float, float, int]:
    """The lag (s) at the smallest of ``costs`` over the evenly spaced ``grid_s``, refined by a parabola through its
    neighbours; the share of the cost at lag 0 it removes; and the grid index."""
    i = int(np.argmin(costs))
    lag = float(grid_s[i])
    if 0 < i < costs.size - 1:
        c0, c1, c2 = costs[i - 1:i + 2]
        denom = c0 - 2 * c1 + c2
        if denom > 0:
            lag += 0.5 * (c0 - c2) / denom * float(grid_s[1] - grid_s[0])
    zero = costs[int(np.argmin(np.abs(grid_s)))]
    return lag, float(1 - costs[i] / zero) if zero > 0 else 0.0, i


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


__all__ = ["MAX_LAG_SAMPLES", "LAG_MIN_RATE_RAD_S", "LAG_MAX_POINTS", "LagEstimate", "kinematic_lag", "kinematic_lag_s",
           "KinematicRotation", "kinematic_rotation", "kinematic_cost", "DERIVATIVE_LAG_WINDOW_S", "DERIVATIVE_LAG_STEP_S",
           "DERIVATIVE_LAG_MAX_POINTS",
           "SmoothedReference", "derivative_squares", "white_noise_variance", "shift_in_time"]
