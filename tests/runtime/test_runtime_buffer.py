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


def test_gravity_mean_of_a_million_readings_is_unbiased(runner):
    """A sample's int16 gravity mean over 50,000 readings against the float64 mean of the gravity directions it was
    offered (runner's "gravity K N F": K = 20 directions, each its own sample, N = 1e6 readings, each direction's
    gravity turning by 1 rad over the stream). Rounded to nearest, the mean stopped moving once an update fell below
    half a count (here after the first readings: thousands of counts off). Randomised rounding is exact on
    average; the update at a sample's k-th reading errs by e_k in (-1, 1) counts, zero-mean, variance <= 1/4, and
    carries into the n-reading mean with weight k / n, so each mean's error has sigma <= sqrt(sum (k/n)^2 / 4)
    (float32 rounding of the update, <= 3 x 2^-9 counts a step, adds nothing visible); the first reading's
    rounding adds <= 0.5 / n. Bounds: each of the 60 components within 6 sigma, their mean (independent errors)
    within 6 sigma / sqrt(60)."""
    K, N = 20, 1_000_000
    out = runner.run([f"calinit {F:.9g} 1", f"gravity {K} {N} {F:.9g}", "buffer"])
    assert out[0] == f"gravity {K} {N} {N}"
    rows = np.array([[float(x) for x in line.split()] for line in out[1:-1]])
    assert rows.shape == (K, 7) and np.all(rows[:, 3] == N // K), rows[:, 3]
    n = N // K
    f = np.arange(n, dtype=np.float32) / np.float32(n)     # as the runner computes the progress, in float32
    sigma = math.sqrt(sum((k / n) ** 2 for k in range(2, n + 1)) / 4.0)
    errors = []
    for row in rows:
        az = math.atan2(row[1], row[0])
        k = int(round(az / (2 * math.pi / K))) % K
        phi = 0.3 + f.astype(np.float64)
        psi = 0.7 * k
        truth = 32767.0 * np.array([np.sin(phi) * np.cos(psi), np.sin(phi) * np.sin(psi), np.cos(phi)]).mean(axis=1)
        errors.append(row[4:7] - truth)
    errors = np.array(errors)
    assert np.all(np.abs(errors) <= 6 * sigma + 0.5 / n), (np.abs(errors).max(), sigma)
    assert abs(errors.mean()) <= 6 * sigma / math.sqrt(errors.size), (errors.mean(), sigma)
