"""A yaw wander the flight cannot determine (a zero pivot: a knot without samples and no prior) no longer aborts the
whole flight: the fit is made without the wander, as where the wander does not lower the held-back residual."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import compasscal.flight.reference as reference
from compasscal.flight.fit import fit_flight, prepare_samples
from flight_helpers import simulate_flight


@pytest.mark.parametrize("seed", [0, 1])
def test_an_undetermined_wander_is_left_out_not_a_refusal(monkeypatch, seed):
    log, truth = simulate_flight(seed=seed, duration_s=300.0)
    samples = prepare_samples(log, 0)
    t = samples.t_s - samples.t_s[0]
    gap = (t > 100.0) & (t < 140.0)    # 40 s without samples: knots 11-13 (10 s apart) have none
    keep = ~gap
    samples = replace(samples, t_s=samples.t_s[keep], raw=samples.raw[keep], field_ned=samples.field_ned[keep],
                      signal=None if samples.signal is None else samples.signal[keep])
    without = fit_flight(samples, yaw_nuisance=False)
    monkeypatch.setattr(reference, "YAW_PRIOR_DEG", np.inf)    # no prior: the empty knots' pivots are zero
    fit = fit_flight(samples)
    note = [n for n in fit.notes if n.startswith("the logged yaw's wander is not modelled: ")]
    assert len(note) == 1 and "is not determined at its knot" in note[0] and "zero residual" in note[0]
    assert fit.reference_yaw == {"used": False}
    # the fit without the wander, to the bit, and the truth's offsets within 4 of its own standard errors (its
    # covariance: the jackknife over time blocks carries the unmodelled wander)
    np.testing.assert_array_equal(fit.W, without.W)
    np.testing.assert_array_equal(fit.offset, without.offset)
    sd = np.sqrt(np.trace(fit.covariance[:3, :3]))
    assert np.linalg.norm(fit.offset - truth.offset_ut) <= 4 * sd
