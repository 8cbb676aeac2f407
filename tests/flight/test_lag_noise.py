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
