"""The calibrator's buffer: a reading is only averaged with readings within the spacing (a full buffer widens the
spacing and merges its closest samples rather than averaging a far reading into one), every reading is used with
or without an accelerometer, and an accelerometer in the wrong units is refused, not silently ignored.

Tolerance of the offset against truth on a sweep: the device's own 1-sigma offset error (its covariance) times 4,
plus the bias of averaging readings on a curved surface: the mean of readings spread over a cap of chord radius
<= s (the spacing at the fit) lies at most s^2 / (2 F) inside the sphere, and a radial bias of at most b anywhere
moves the fitted centre by at most b."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from compasscal.estimators import crlb
from compasscal.simulation import simulate
from test_runtime_fit import run_stream

F = 50.0


def _sweep(n: int, turns: int, seed: int, offset: np.ndarray) -> np.ndarray:
    """A pole-to-pole spiral: the buffer fills on the first half of the sphere, the rest is new directions."""
    rng = np.random.default_rng(seed)
    z = np.linspace(1, -1, n)
    phi = np.linspace(0, 2 * np.pi * turns, n)
    r = np.sqrt(1 - z ** 2)
    return F * np.c_[r * np.cos(phi), r * np.sin(phi), z] + offset + rng.normal(scale=0.05, size=(n, 3))


@pytest.mark.parametrize("n,turns", [(900, 20), (1500, 40)])
def test_far_readings_are_not_averaged_into_a_full_buffer(runner, n, turns):
    truth = np.array([10.0, -5.0, 3.0])
    for seed in range(2):
        res = run_stream(runner, _sweep(n, turns, seed, truth))
        assert res["state"] == "good", res["reason"]
        bound = 4 * res["offset_std"] + res["spacing"] ** 2 / (2 * F)
        assert np.all(np.abs(res["offset"] - truth) <= bound), (res["offset"] - truth, bound)
        assert res["weights"].sum() == res["seen"]
        # the spacing widened (the buffer was full before the sweep ended) by whole steps of 1.25
        steps = math.log(res["spacing"] / (2 * F * math.sin(math.radians(6.3) / 2)), 1.25)
        assert steps >= 0.99 and abs(steps - round(steps)) < 0.02, steps


def test_every_reading_is_used_with_an_accelerometer_and_the_bound_holds(runner):
    """Readings of one field direction at another attitude are averaged too (only their gravity direction is
    kept apart), so the accelerometer costs the fit nothing: RMSE over K seeds against the Cramer-Rao bound of the
    readings offered, 1.2x with the chi-square allowance of the mag-only test (test_runtime_fit)."""
    K = 30
    err, bound2 = [], []
    for seed in range(K):
        sim = simulate(2000, motion="sphere", noise_std=0.3, seed=seed)
        res = run_stream(runner, sim.recording.mag, sim.recording.accel_mps2)
        assert res["state"] == "good", res["reason"]
        assert res["weights"].sum() == res["seen"] == res["accel_seen"]
        err.append(np.sum((res["offset"] - sim.truth.offset) ** 2))
        bound2.append(crlb.fisher_mag_only(sim.truth.offset, sim.truth.matrix, sim.field_body[:res["seen"]],
                                           0.3)["offset_rmse_bound"] ** 2)
    ratio = np.sqrt(np.mean(err) / np.mean(bound2))
    assert ratio <= 1.2 * np.sqrt(stats.chi2.ppf(0.999, 3 * K) / (3 * K)), ratio


def test_accelerometer_in_g_is_refused_unless_gravity_says_g(runner):
    sim = simulate(2000, motion="sphere", noise_std=0.3, seed=1)
    flipped = sim.recording.accel_mps2 * np.array([1.0, -1.0, 1.0])   # a mis-signed y axis
    in_g = run_stream(runner, sim.recording.mag, flipped / 9.80665)
    assert (in_g["state"], in_g["reason"]) == ("refused", "accel_units")
    assert in_g["accel_at_gravity"] == 0 and "reason=accel_units" in in_g["status"]
    # told the units (calinit F uT_per_unit residual heading dip_scatter dip fit_after gravity): checked as in m/s^2
    told = "10 2.5 5 60 900 1"
    bad = run_stream(runner, sim.recording.mag, flipped / 9.80665, extra=told)
    assert (bad["state"], bad["reason"]) == ("refused", "mounting")
    good = run_stream(runner, sim.recording.mag, sim.recording.accel_mps2 / 9.80665, extra=told)
    mps2 = run_stream(runner, sim.recording.mag, sim.recording.accel_mps2)
    assert good["state"] == mps2["state"] == "good"
    # the same gravity directions up to float32 rounding of the unit change (a few ulp of a unit vector)
    assert abs(good["dip_std_deg"] - mps2["dip_std_deg"]) < 1e-3 and good["dip_std_deg"] >= 0
