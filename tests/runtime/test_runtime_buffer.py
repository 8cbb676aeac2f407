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


def _gravity_fixed(runner, K, N, noise, mode):
    """Runner's "gravityfix": K samples of N / K readings, each with a fixed gravity direction (mode 0 flat on body
    +-z, mode 1 about +-20,300 counts on x and y); rows of the float64 mean offered, its range, and the range of the
    int16 mean over the stream (the runner's sample k is buffer sample k: asserted through the count and weights)."""
    out = runner.run([f"calinit {F:.9g} 1", f"gravityfix {K} {N} {F:.9g} {noise:.9g} {mode}", "buffer"])
    rows = np.array([[float(x) for x in line.split()[1:]] for line in out[:K]])
    buf = np.array([[float(x) for x in line.split()] for line in out[K:-1]])
    assert buf.shape == (K, 7) and np.all(buf[:, 3] == N // K), buf[:, 3]
    return {"exact": rows[:, 1:4], "lo": rows[:, 4:7], "hi": rows[:, 7:10], "dlo": rows[:, 10:13],
            "dhi": rows[:, 13:16], "final": buf[:, 4:7]}


def _rounding_sigma(n: int, spread: float = math.inf) -> float:
    """Bound on the sd of an n-reading int16 mean's randomised-rounding error: the update at reading k, delta_k,
    errs by frac(delta_k) (1 - frac(delta_k)) <= min(1/4, |delta_k|) in variance and carries with weight k / n;
    |delta_k| <= (spread + |error so far|) / k, the spread of the values offered bounding their distance from the
    running mean, and the error so far within 6 sqrt(k / 12) (the general bound, spread = inf)."""
    k = np.arange(2, n + 1, dtype=np.float64)
    var = np.minimum(0.25, (spread + 6 * np.sqrt(k / 12)) / k)
    return float(math.sqrt(np.sum((k / n) ** 2 * var)))


def test_gravity_mean_of_a_flat_device_keeps_its_sign(runner):
    """A device lying flat: gravity exactly on body +-z, the int16 mean at +-32767. Rounding mean + update + u in
    float32 there (a step of 2^-9) gave 32767.5 -> 32768, which wrapped to -32768 about once per 1,000 updates
    (tests against the build of 2c37e84: every sample flipped). The mean stays on its side and, over the whole
    stream, within 6 sigma of the values offered; the final mean within 6 sigma + 0.5 / n of the float64 mean."""
    K, N = 4, 200_000
    r = _gravity_fixed(runner, K, N, 0.0, 0)
    sign = np.where(np.arange(K) % 2 == 0, 1.0, -1.0)
    s = _rounding_sigma(N // K)
    assert np.all(r["dlo"][:, 2] * sign > 0) and np.all(r["dhi"][:, 2] * sign > 0), (r["dlo"], r["dhi"])
    assert np.all(r["dlo"][:, 2] >= np.minimum(r["lo"][:, 2] - 6 * s, -32767)), (r["dlo"], r["lo"])
    assert np.all(r["dhi"][:, 2] <= np.minimum(r["hi"][:, 2] + 6 * s, 32767)), (r["dhi"], r["hi"])
    assert np.all(np.abs(r["final"] - r["exact"]) <= 6 * s + 0.5 / (N // K)), (r["final"], r["exact"])


def test_gravity_mean_is_unbiased_at_20000_counts(runner):
    """Ties at k + 0.5 of mean + update + u (one float32 step, 2^-9 at |mean| >= 16384, per update) went away from
    zero, and the running mean carries them with weight k / n: about +-25 counts after 50,000 readings at +-20,000
    (the build of 2c37e84). K = 20 samples, 20 components at about +20,300 and 20 at -20,300 (accelerometer noise
    +-0.001 g, a spread of ~70 counts); each sign's mean error is a mean of independent errors (distinct hash keys),
    within 6 sigma / sqrt(20) of zero, sigma from _rounding_sigma with the measured spread (~14 counts, so ~18
    counts allowed), where the away-from-zero ties give +-25."""
    K, N = 20, 1_000_000
    r = _gravity_fixed(runner, K, N, 0.001, 1)
    err = (r["final"] - r["exact"])[:, :2].ravel()
    x = r["exact"][:, :2].ravel()
    assert np.all(np.abs(x) >= 16384)
    s = _rounding_sigma(N // K, float(np.max(r["hi"] - r["lo"])))
    for side in (x > 0, x < 0):
        assert side.sum() == 20 and abs(err[side].mean()) <= 6 * s / math.sqrt(20), (err[side].mean(), s)


def test_flat_rest_then_a_sphere_keeps_the_rest_samples_gravity_and_dip(runner):
    """The reviewer's scenario: 5,000 readings at rest, lying flat (gravity on body z, accelerometer noise 0.01
    m/s^2), then a 3,000-reading sphere. The build of 2c37e84 wrapped the rest sample's gravity mean (z 2,530 of
    32,767, dip_mean 24.6 deg, still "good"). Bounds: the heaviest sample holds w readings, at least 5,000 of them at
    rest, the others' z >= -32,767, so its z is at least (sum of the rest readings' z - (w - 5,000) 32,767) / w less
    6 sigma; each reading's true dip is 60 deg and a sample only averages readings whose field lies within the
    spacing chord s of its own (angle 2 asin(s / 2F)), the fitted field direction errs from the true one by the
    angle measured here against the simulation's truth, and the int16 mean by 6 sigma / 32,767 rad: the weighted
    dip mean lies within their sum of 60 deg."""
    sim = simulate(3000, motion="sphere", noise_std=0.3, seed=1, dip_deg=60.0)
    mag, acc, Fs = sim.recording.mag, sim.recording.accel_mps2, sim.truth.field_strength
    i0 = int(np.argmin(np.linalg.norm(acc / np.linalg.norm(acc, axis=1)[:, None] - [0, 0, -1], axis=1)))
    rng = np.random.default_rng(0)
    rest_mag = mag[i0] + rng.normal(0, 0.3, (5000, 3))
    rest_acc = np.array([0.0, 0.0, -9.80665]) + rng.normal(0, 0.01, (5000, 3))
    res = run_stream(runner, np.r_[rest_mag, mag], np.r_[rest_acc, acc], field_strength=Fs,
                     extra="10 2.5 5.73 60 8000 9.80665")
    assert res["state"] == "good", res["reason"]
    j = int(np.argmax(res["weights"]))
    w = res["weights"][j]
    rest_z = -rest_acc[:, 2] / np.linalg.norm(rest_acc, axis=1) * 32767.0
    s = _rounding_sigma(int(w))
    assert 5000 <= w and res["down"][j][2] >= (rest_z.sum() - (w - 5000) * 32767.0) / w - 6 * s, (w, res["down"][j])
    # the fitted field direction against the true one at the rest attitude (the fit's matrix is symmetric: it may
    # differ from the truth by a rotation, which the dip sees)
    fitted = res["matrix"] @ (mag[i0] - res["offset"])
    cos = fitted @ sim.field_body[i0] / (np.linalg.norm(fitted) * np.linalg.norm(sim.field_body[i0]))
    bound = (2 * math.asin(res["spacing"] / (2 * Fs)) + math.acos(min(1.0, cos)) + 6 * s / 32767.0
             + 4 * 0.01 / 9.80665)   # the rest readings' accelerometer noise, 4 sigma
    assert abs(res["dip_mean_deg"] - 60.0) <= math.degrees(bound), (res["dip_mean_deg"], math.degrees(bound))
