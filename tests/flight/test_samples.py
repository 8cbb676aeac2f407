"""FlightSamples: the expected body field from the attitude slerp, its lag-0 cache, and subsets of the samples."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Slerp

from compasscal.flight.fit import prepare_samples
from flight_helpers import simulate_flight


def _samples():
    log, _ = simulate_flight(seed=3, duration_s=120.0, rate_hz=50.0)
    return log, prepare_samples(log, 0)


def test_expected_body_is_the_slerped_attitude_applied_at_every_lag():
    log, samples = _samples()
    scipys = Slerp(log.attitude_t_s, log.attitude)
    for lag_s in (0.0, 0.013, -0.05):
        t = np.clip(samples.t_s - lag_s, log.attitude_t_s[0], log.attitude_t_s[-1])
        truth = scipys(t).inv().apply(samples.field_ned)
        np.testing.assert_allclose(samples.expected_body(lag_s), truth, atol=1e-11)   # uT, of a ~50 uT field
        rows = np.arange(0, samples.t_s.size, 7)
        np.testing.assert_allclose(samples.expected_body(lag_s, rows), truth[rows], atol=1e-11)
        np.testing.assert_allclose(samples.ned_to_body(lag_s).apply(samples.field_ned), truth, atol=1e-11)


def test_a_subset_made_by_replace_does_not_reuse_the_lag0_cache():
    _, samples = _samples()
    full = samples.expected_body(0.0)                      # fills the cache of the full samples
    keep = np.zeros(samples.t_s.size, dtype=bool)
    keep[::3] = True
    sub = replace(samples, t_s=samples.t_s[keep], raw=samples.raw[keep], field_ned=samples.field_ned[keep],
                  signal=None if samples.signal is None else samples.signal[keep])
    np.testing.assert_allclose(sub.expected_body(0.0), full[keep], atol=1e-12)
    assert sub.expected_body(0.0).shape == (np.count_nonzero(keep), 3)
