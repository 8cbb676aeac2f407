"""The kinematic lag estimator (d b/dt = -omega x b) on a known, noise-free lag."""

from __future__ import annotations

import numpy as np

from compasscal.estimators.timing import kinematic_lag, kinematic_lag_s


def test_kinematic_lag_recovers_a_known_delay():
    """A constant world field seen by a body turning about changing axes, the magnetometer delayed by 0.6 samples:
    the lag estimate must return it to a small fraction of a sample (noise-free; the parabola's bias is ~0.05)."""
    from scipy.spatial.transform import Rotation
    dt, tau = 0.01, 0.006
    t = np.arange(0, 20, dt)

    def attitude(tt):
        return Rotation.from_rotvec(np.column_stack([1.5 * np.sin(0.7 * tt), 1.2 * np.sin(0.5 * tt + 1),
                                                     2.0 * np.sin(0.3 * tt + 2)]))
    # body rate from R(t - h)^T R(t + h) (central difference)
    h = 1e-4
    gyro = (attitude(t - h).inv() * attitude(t + h)).as_rotvec() / (2 * h)
    world = np.array([20.0, 0.0, 40.0])
    mag = attitude(t - tau).inv().apply(world)
    lag = kinematic_lag_s(mag, gyro, t)
    assert abs(lag + tau) < 0.1 * dt
    est = kinematic_lag(mag, gyro, t)
    assert est.lag_s == lag and est.n_fast > 100 and est.std_s < 0.1 * dt



def _plain_lag_costs(b, w_all, t, max_lag, min_rate):
    """The kinematic lag's cost and count per shift as the plain formula: gathered points, np.linalg.norm, np.cross."""
    idx = np.arange(max_lag + 1, b.shape[0] - max_lag - 1)
    idx = idx[::max(1, -(-idx.size // 100_000))]
    db = (b[idx + 1] - b[idx - 1]) / (t[idx + 1] - t[idx - 1])[:, None]
    finite = np.all(np.isfinite(db), axis=1)
    cost, count = [], []
    for k in range(-max_lag, max_lag + 1):
        w = w_all[idx + k]
        m = finite & (np.linalg.norm(w, axis=1) > min_rate) & np.all(np.isfinite(w), axis=1)
        count.append(int(m.sum()))
        cost.append(float(np.mean(np.sum((db[m] + np.cross(w[m], b[idx][m])) ** 2, axis=1))))
    return np.array(cost), np.array(count)


def test_kinematic_lag_is_the_plain_per_shift_formula_to_the_bit():
    """The shifts read the gyro as strided views, |omega| once per row and the cross product by columns (issue 23):
    the lag, its standard error and the count against the plain gathered formula's parabola, to the bit, on a
    recording thinned to 1e5 points (step 3) with NaN gyro rows and slow stretches."""
    from compasscal.estimators.timing import LAG_MIN_RATE_RAD_S, MAX_LAG_SAMPLES
    from compasscal.simulation import simulate
    rec = simulate(300_001, motion="sphere", noise_std=0.3, seed=4).recording
    mag, gyro = rec.mag, rec.gyro_rad_s * np.where(np.arange(300_001) % 5000 < 1500, 0.2, 1.0)[:, None]
    gyro[::97] = np.nan
    cost, count = _plain_lag_costs(mag, gyro, rec.t_s, MAX_LAG_SAMPLES, LAG_MIN_RATE_RAD_S)
    i = int(np.argmin(cost))
    curvature = cost[i - 1] - 2 * cost[i] + cost[i + 1]
    dt = float(np.median(np.diff(rec.t_s)))
    lag = (i - MAX_LAG_SAMPLES + 0.5 * (cost[i - 1] - cost[i + 1]) / curvature) * dt
    std = np.sqrt(cost[i] / (0.5 * curvature * count[i])) * dt
    est = kinematic_lag(mag, gyro, rec.t_s)
    assert 0 < i < cost.size - 1 and est.n_fast == count[i] < 100_000
    assert (est.lag_s, est.std_s) == (float(lag), float(std))

def test_interpolant_is_np_interp_of_every_column_to_the_bit():
    """The derivative match's interpolation (one search for all columns, slopes made once) against np.interp
    itself, on jittered, partly repeated time stamps and at points before, on, between and after them; and its
    components' rows (``columns``) the same to the bit."""
    from compasscal.estimators.timing import _Interpolant
    rng = np.random.default_rng(11)
    t = np.cumsum(rng.uniform(0.0, 0.02, 5000))
    t[100:103] = t[100]                                       # a repeated time stamp
    values = rng.normal(size=(t.size, 3))
    x = np.concatenate([[t[0] - 1.0, t[0], t[100], t[-1], t[-1] + 1.0], np.sort(rng.uniform(t[0], t[-1], 3000))])
    expected = np.column_stack([np.interp(x, t, column) for column in values.T])
    series = _Interpolant(t, values)
    assert np.array_equal(series(x), expected)
    # by component (the derivative match's form), with the ends and without (its own gathers), in a window
    assert np.array_equal(series.columns(x), expected.T)
    inside = x[5:]
    assert np.array_equal(series.columns(inside), expected[5:].T)
    assert np.array_equal(series.columns(inside, series.window(inside.min(), inside.max())), expected[5:].T)


def derivative_match(t, measured, t_ref, reference, grid):
    """(lag, gain, cost per lag) of the derivative match as the flight lag takes them (``flight.lag.matched_lag``):
    the mean of ``derivative_squares`` over the instants, its minimum on the grid (``grid_minimum``)."""
    from compasscal.estimators import timing
    found = timing.derivative_squares(t, measured, t_ref, reference, grid)
    assert found is not None
    costs = np.array([float(np.mean(per_lag)) for per_lag in found[1]])
    lag, gain, _ = timing.grid_minimum(grid, costs)
    return lag, gain, costs


def test_derivative_match_costs_are_the_plain_per_lag_formula_to_the_bit():
    """The derivative match evaluates every lag of a few instants at a time, searching only the samples near them
    (issue 23): its cost per lag against the plain formula -- np.interp of every column at every lag over all
    instants, the mean of the squared differences -- on jittered series with a gap, a known lag of 30 ms and
    instants near both ends."""
    from compasscal.estimators import timing
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.008, 0.012, 6000))
    t[3000:] += 2.0                                                        # a 2-s gap in the magnetometer

    def field(tt):
        return np.column_stack([np.sin(0.9 * tt), np.cos(0.4 * tt + 1), np.sin(0.25 * tt) * np.cos(0.7 * tt)])
    signal = field(t - 0.03)                                               # the magnetometer 30 ms late
    t_ref = np.arange(t[0], t[-1], 0.02)
    reference = field(t_ref) + rng.normal(0, 1e-3, (t_ref.size, 3))
    grid = np.arange(-0.2, 0.2001, 0.005)
    lag, gain, costs = derivative_match(t, signal, t_ref, reference, grid)

    meas, ref = timing._box(t, signal, 1.0), timing._box(t_ref, reference, 1.0)
    ok_m, ok_r = np.all(np.isfinite(meas), 1), np.all(np.isfinite(ref), 1)
    tm, tr = t[ok_m], t_ref[ok_r]
    margin = 0.2 + timing.DERIVATIVE_LAG_STEP_S
    at = tr[(tr - margin >= max(tm[0], tr[0])) & (tr + margin <= min(tm[-1], tr[-1]))]
    at = at[::max(1, int(np.ceil(at.size / timing.DERIVATIVE_LAG_MAX_POINTS)))]
    h = timing.DERIVATIVE_LAG_STEP_S

    def slope(tt, v, x):
        return np.column_stack([(np.interp(x + h, tt, c) - np.interp(x - h, tt, c)) / (2 * h) for c in v.T])
    d_ref = slope(tr, ref[ok_r], at)
    # plus the interpolation noise added back, at the fraction between two samples with the sampling taken as even
    # about each instant (its local step)
    raise_by = timing._interpolation_noise(t, signal, 1.0, h)
    k = np.clip(np.searchsorted(tm, at, side="right") - 1, 0, tm.size - 2)
    offset, step = (at - tm[k]) / (tm[k + 1] - tm[k]), tm[k + 1] - tm[k]
    plain = [float(np.mean(np.sum((slope(tm, meas[ok_m], at + g) - d_ref) ** 2, axis=1)
                           + raise_by * ((offset + g / step) % 1.0) * (1 - (offset + g / step) % 1.0)))
             for g in grid]
    assert raise_by > 0
    np.testing.assert_allclose(costs, plain, rtol=1e-12)
    assert abs(lag - 0.03) < 0.01 and gain > 0


def test_a_shared_smoothed_reference_gives_the_same_squares_to_the_bit():
    """The refits match newly calibrated series against one reference, smoothed once (``SmoothedReference``, issue
    23): against a fresh smoothing per match, for two measured series (the second starting later, which moves the instants),
    over the whole grid and over part of it with the whole grid's span, to the bit."""
    from compasscal.estimators import timing
    rng = np.random.default_rng(8)
    t = np.cumsum(rng.uniform(0.008, 0.012, 5000))

    def field(tt):
        return np.column_stack([np.sin(0.9 * tt), np.cos(0.4 * tt + 1), np.sin(0.25 * tt) * np.cos(0.7 * tt)])
    t_ref = np.arange(t[0], t[-1], 0.02)
    reference = field(t_ref) + rng.normal(0, 1e-3, (t_ref.size, 3))
    first = field(t - 0.03) + rng.normal(0, 1e-3, (t.size, 3))
    late = t[60:]                                                    # a later start moves the instants
    second = 1.01 * field(late - 0.035)
    grid = np.arange(-0.2, 0.2001, 0.005)
    shared = timing.SmoothedReference(t_ref, reference)
    for tm, measured, part in ((t, first, grid), (t, first, grid[30:51]), (late, second, grid),
                               (late, second, grid[25:46]), (t, first, grid)):
        fresh = timing.derivative_squares(tm, measured, t_ref, reference, part, span_s=0.2)
        again = timing.derivative_squares(tm, measured, t_ref, reference, part, span_s=0.2, smoothed=shared)
        assert fresh is not None and again is not None
        assert np.array_equal(fresh[0], again[0]) and np.array_equal(fresh[1], again[1])


def test_the_fraction_between_samples_is_numpys_remainder_to_the_bit():
    """``derivative_squares`` takes the fraction x % 1.0 as x - floor(x) (issue 23: ~5x cheaper): both are the
    exact fraction rounded once; checked on both signs, tiny values, near-integers, signed zeros and large x."""
    rng = np.random.default_rng(2)
    x = np.concatenate([rng.normal(0, 3, 100_000), rng.normal(0, 1e-18, 1000), np.arange(-50, 50, 0.25),
                        [-0.0, 0.0, -1e-300, 1 - 2 ** -53, -(1 - 2 ** -53), 2 ** 52 + 0.5, -2 ** 52 - 1, 1e15 + 0.3]])
    assert np.array_equal((x % 1.0).view(np.int64), (x - np.floor(x)).view(np.int64))


def test_derivative_match_is_not_pulled_to_half_samples_by_the_interpolated_noise():
    """White noise on the measured series, linearly interpolated at a fraction f between two samples, loses
    f (1 - f) of its variance's step-to-step part, which pulled the lag to odd multiples of half a sample (50 Hz,
    true 20 / 40 ms: 14.2-25.6 / 34.3-45.8 ms over six noise draws); with it added back the estimates are 19.8-20.1
    / 39.6-40.2 ms. Tolerance 1.5 ms: a quarter of that pull, several times the spread."""
    rng = np.random.default_rng(3)
    t = np.arange(0, 600, 0.02)

    def field(tt):
        return np.column_stack([np.sin(0.3 * tt), np.cos(0.2 * tt + 1), np.sin(0.11 * tt) * np.cos(0.17 * tt)])
    grid = np.arange(-0.2, 0.2001, 0.005)
    for lag in (0.020, 0.040):
        for _ in range(3):
            noisy = field(t - lag) + rng.normal(0, 0.01, (t.size, 3))
            assert abs(derivative_match(t, noisy, t, field(t), grid)[0] - lag) < 1.5e-3
