"""The lag chooser's correction for the slerp's averaging of the logged attitude's white noise (flight/lag.py,
issue 20): the share of the noise variance the slerp removes at each lag, and the white noise variance it scales."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.estimators.timing import white_noise_variance
from compasscal.flight.lag import _interpolated_share
from compasscal.flight.fit import prepare_samples

from flight_helpers import simulate_flight


def test_the_share_the_slerp_removes_between_two_attitudes():
    # attitudes and magnetometer every 20 ms at the same instants: a lag of whole samples interpolates nothing, half
    # a sample averages two attitudes equally (variance (1/2)^2 + (1/2)^2 = 1/2 of one: share 1/2), a quarter 3/8
    log, _ = simulate_flight(seed=4, duration_s=60.0)
    samples = prepare_samples(log, 0)
    rows = np.arange(100, 2900)
    assert np.median(np.diff(samples.attitude.times)) == pytest.approx(0.02)
    for lag, share in ((0.04, 0.0), (0.03, 0.5), (0.035, 0.375), (-0.005, 0.375)):
        np.testing.assert_allclose(_interpolated_share(samples, lag, rows), share, atol=1e-6)


def test_white_noise_variance_of_a_smooth_signal_with_noise():
    # 3 components of sd 0.1 on a smooth curve, uneven sampling: the summed variance 0.03, to the estimator's
    # spread (medians of 20,000 values: seeds 0-19 within 1.0 % rms of it, mean +0.006 %; 5 % allowed)
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.015, 0.025, 20000))
    smooth = np.column_stack([np.sin(0.5 * t), np.cos(0.3 * t), 0.2 * t])
    est = white_noise_variance(t, smooth + 0.1 * rng.standard_normal(smooth.shape))
    assert est == pytest.approx(0.03, rel=0.05)
    assert white_noise_variance(t, smooth) < 1e-6


def test_the_field_at_the_knots_is_the_expected_field_at_lag_0_where_they_share_time_stamps():
    """``lag._field_at_knots`` takes the expected field at lag 0 it is given where the magnetometer is logged with
    the attitude (issue 23: a rotation and three interpolations of a 1-hour log saved): the same arrays to the bit
    as it makes itself, and it makes them where the time stamps differ."""
    from compasscal.flight.lag import _field_at_knots

    log, _ = simulate_flight(seed=4, duration_s=60.0)
    samples = prepare_samples(log, 0)
    b0 = samples.expected_body(0.0)
    t_made, made = _field_at_knots(samples)
    t_given, given = _field_at_knots(samples, b0)
    assert given is b0 and np.array_equal(t_made, t_given) and made.tobytes() == given.tobytes()
    fewer = _field_at_knots(samples, b0[1:])          # not the samples' field: made, not taken
    assert fewer is not None and fewer[1].tobytes() == made.tobytes()


def test_white_noise_variance_is_the_median_formula_to_the_bit():
    """Its medians per contiguous component (core.arrays.median, issue 23) are np.median along axis 0, summed in the
    same order: the same figure to the bit, on long and short series, one and three components, a repeated time."""
    rng = np.random.default_rng(3)
    for n in (12, 1000, 20001, 360000):
        for k in (1, 3):
            t = np.cumsum(rng.uniform(0.005, 0.015, n))
            t[n // 3] = t[n // 3 - 1]
            v = np.cumsum(rng.normal(size=(n, k)), axis=0) * 0.01 + rng.normal(size=(n, k))
            span = t[2:] - t[:-2]
            ok = span > 0
            a = np.where(ok, (t[2:] - t[1:-1]) / np.where(ok, span, 1.0), 0.5)
            e = v[1:-1] - a[:, None] * v[:-2] - (1 - a)[:, None] * v[2:]
            scaled = e * e / (1 + a * a + (1 - a) ** 2)[:, None]
            assert white_noise_variance(t, v) == float(np.sum(np.median(scaled[ok], axis=0))) / 0.4549


@pytest.mark.parametrize("n", [0, 1, 2, 5, 19, 20, 21, 49999, 50001, 360000])
def test_spread_rows_are_np_unique_of_the_rounded_spacing(n):
    from compasscal.flight.lag import spread_rows
    for at_most in (1, 3, 20, 50000):
        want = np.unique(np.linspace(0, n - 1, min(n, at_most)).astype(np.int64))
        got = spread_rows(n, at_most)
        assert got.dtype == want.dtype and np.array_equal(got, want)
