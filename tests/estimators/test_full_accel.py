"""Joint magnetometer + accelerometer fit (latent-attitude maximum likelihood).

Tolerances: the RMSE over K seeds of an efficient estimator is below bound * sqrt(chi2.ppf(0.999, 3K) / 3K) with
probability 0.999; we allow 10 % inefficiency on top (the issue's target on tilt-limited data is 1.3x, measured
1.01-1.04x). Covariance: mean Mahalanobis distance over K seeds ~ chi^2_{3K} / K.
"""

import numpy as np
import pytest
from scipy import stats

from compasscal.estimators import crlb
from compasscal.estimators import full_accel
from compasscal.simulation import simulate

K = 30


def limit(k, inefficiency=1.10):
    return inefficiency * np.sqrt(stats.chi2.ppf(0.999, 3 * k) / (3 * k))


def _fit(sim, **kw):
    return full_accel.fit(sim.recording.mag, accel=sim.recording.accel_mps2, field_strength=sim.truth.field_strength,
                          **kw)


def test_tilt_limited_reaches_the_joint_bound_and_covariance_is_right():
    err2, bound2, maha = [], [], []
    for seed in range(K):
        sim = simulate(300, motion="tilt", max_tilt_deg=20, noise_std=0.3, misalignment_deg=1.5, seed=seed)
        r = _fit(sim)
        e = r.offset - sim.truth.offset
        err2.append(e @ e)
        bound2.append(crlb.hard_iron_crlb(sim, "joint")["offset_rmse_bound"] ** 2)
        maha.append(e @ np.linalg.solve(r.covariance[:3, :3], e))
        assert r.frame == "accelerometer" and np.linalg.det(r.matrix) > 0
    assert np.sqrt(np.mean(err2) / np.mean(bound2)) < limit(K)
    assert stats.chi2.ppf(0.0005, 3 * K) / K < np.mean(maha) < stats.chi2.ppf(0.9995, 3 * K) / K


def test_full_sphere_recovers_rotation_and_dip():
    err2, bound2 = [], []
    for seed in range(K):
        sim = simulate(1000, motion="sphere", noise_std=0.3, misalignment_deg=1.5, seed=seed)
        r = _fit(sim)
        err2.append(np.sum((r.offset - sim.truth.offset) ** 2))
        bound2.append(crlb.hard_iron_crlb(sim, "joint")["offset_rmse_bound"] ** 2)
        # the full W, rotation included: (W_fit W_true^-1) is the identity to the bound's order (~1e-3 rad)
        R = r.matrix @ np.linalg.inv(sim.truth.matrix)
        assert np.abs(R - np.eye(3)).max() < 3e-3
        assert abs(r.dip_deg - sim.truth.dip_deg) < 6 * r.info["dip_std_deg"]
    assert np.sqrt(np.mean(err2) / np.mean(bound2)) < limit(K)


def test_non_static_rows_contribute_only_the_magnitude():
    sim = simulate(1000, motion="sphere", noise_std=0.3, misalignment_deg=1.5, seed=5)
    acc = sim.recording.accel_mps2.copy()
    acc[::3] = np.nan
    r = full_accel.fit(sim.recording.mag, accel=acc, field_strength=50.0)
    ref = _fit(sim)
    assert r.info["n_static"] == 1000 - len(acc[::3])
    assert np.linalg.norm(r.offset - sim.truth.offset) < 5 * np.sqrt(np.trace(r.covariance[:3, :3]))
    assert np.abs(r.matrix - ref.matrix).max() < 5e-3 * np.abs(ref.matrix).max()


def test_unit_agnostic_and_scale_rule():
    sim = simulate(600, motion="tilt", noise_std=0.3, seed=2)
    a = full_accel.fit(sim.recording.mag, accel=sim.recording.accel_mps2)
    b = full_accel.fit(sim.recording.mag * 20.0, accel=sim.recording.accel_mps2 / 9.80665)
    np.testing.assert_allclose(b.offset, 20 * a.offset, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b.matrix, a.matrix, atol=1e-7)
    assert abs(np.linalg.det(a.matrix) - 1) < 1e-9
    assert abs(b.dip_deg - a.dip_deg) < 1e-6


def test_interface():
    assert full_accel.NAME == "full-accel" and full_accel.N_PARAMS == 13 and full_accel.NEEDS_ACCEL
    sim = simulate(300, seed=1)
    r = _fit(sim)
    for key in ("condition_number", "determinant", "jacobian_condition", "rotation_deg"):
        assert key in r.info
    assert r.covariance.shape == (12, 12)


def _max_rel_to_std(a, b):
    sd = np.sqrt(np.diag(b.covariance))
    d = np.concatenate([a.offset - b.offset, (a.matrix - b.matrix).ravel()])
    return float(np.max(np.abs(d) / sd))


def test_subsample_then_polish_gives_the_all_data_optimum():
    # large-N path (converge on every 10th row, then Gauss-Newton polish on all rows) against the plain fit on all rows
    for motion in ("sphere", "tilt"):
        sim = simulate(20000, motion=motion, max_tilt_deg=20, noise_std=0.3, misalignment_deg=1.5, seed=3)
        acc = sim.recording.accel_mps2.copy()
        acc[::7] = np.nan  # some rows without gravity
        w = np.random.default_rng(0).uniform(0.5, 2.0, 20000)
        for weights in (None, w):
            plain = full_accel.fit(sim.recording.mag, accel=acc, weights=weights, subsample_above=10 ** 9)
            fast = full_accel.fit(sim.recording.mag, accel=acc, weights=weights, subsample_above=4000,
                                  subsample=2000)
            assert plain.info["mode"] == "all" and fast.info["mode"] == "subsample+polish"
            assert fast.info["subsample_stride"] == 10 and fast.converged and not fast.warnings
            assert _max_rel_to_std(fast, plain) < 0.02
            assert abs(fast.dip_deg - plain.dip_deg) < 0.02 * plain.info["dip_std_deg"]
            sd = np.sqrt(np.diag(plain.covariance))
            assert np.abs((fast.covariance - plain.covariance) / np.outer(sd, sd)).max() < 1e-2
            # sigma_m: the subsample's start fit evaluated on all rows (excess ~ P / subsample in variance)
            assert abs(fast.info["noise_std"] / plain.info["noise_std"] - 1) < 5e-3


def test_chunked_equals_unchunked(monkeypatch):
    sim = simulate(3000, motion="tilt", max_tilt_deg=20, noise_std=0.3, misalignment_deg=1.5, seed=4)
    acc = sim.recording.accel_mps2.copy()
    acc[::5] = np.nan
    ref = full_accel.fit(sim.recording.mag, accel=acc, field_strength=50.0)  # one chunk
    monkeypatch.setattr(full_accel, "CHUNK", 257)
    small = full_accel.fit(sim.recording.mag, accel=acc, field_strength=50.0)
    assert _max_rel_to_std(small, ref) < 1e-6
    np.testing.assert_allclose(small.covariance, ref.covariance, rtol=1e-6, atol=1e-9 * np.abs(ref.covariance).max())
    # the stateless passes of the polish too
    fast = full_accel.fit(sim.recording.mag, accel=acc, field_strength=50.0, subsample_above=1000, subsample=500)
    monkeypatch.setattr(full_accel, "CHUNK", 8192)
    fast_ref = full_accel.fit(sim.recording.mag, accel=acc, field_strength=50.0, subsample_above=1000, subsample=500)
    assert _max_rel_to_std(fast, fast_ref) < 1e-6


def test_large_n_is_linear_and_fast():
    import time

    sim = simulate(200000, motion="sphere", noise_std=0.3, misalignment_deg=1.5, seed=0)
    t0 = time.perf_counter()
    r = full_accel.fit(sim.recording.mag, accel=sim.recording.accel_mps2, field_strength=50.0)
    dt = time.perf_counter() - t0
    assert r.info["mode"] == "subsample+polish" and r.converged
    e = r.offset - sim.truth.offset
    assert e @ np.linalg.solve(r.covariance[:3, :3], e) < stats.chi2.ppf(0.9999, 3)
    assert dt < 5.0  # ~0.5 s on one core; generous for loaded CI machines


def test_reduced_normal_equations_are_the_dense_schur_complement():
    # the structured per-chunk accumulation against the textbook one: the dense Jacobian of every residual (mag and
    # gravity, weighted) in the 13 global and 3 N latent parameters by central differences, then
    # H = Jt^T Jt - Jt^T Jp (Jp^T Jp + eps)^-1 Jp^T Jt, g the same complement of J^T r, at fixed attitudes
    rng = np.random.default_rng(5)
    n = 40
    sim = simulate(n, motion="sphere", noise_std=0.3, misalignment_deg=1.5, seed=6)
    mag = sim.recording.mag
    x = (mag - mag.mean(axis=0)) / 40.0
    ghat, ok = full_accel.gravity_directions(sim.recording.accel_mps2)
    ok[::4] = False   # some rows without gravity
    w = rng.uniform(0.5, 2.0, n)
    p = np.concatenate([rng.normal(0, 0.05, 3), (np.eye(3) + rng.normal(0, 0.05, (3, 3))).ravel(), [1.0]])
    sig_m, sig_g = 0.02, 0.03
    prob = full_accel._Problem(x, ghat, ok, sig_m, sig_g, w)
    state = prob.initial_state(p)
    H, g, cost = prob.evaluate(p, (state[0].copy(), state[1].copy()), n_refine=0)

    def residual(q):
        o, D, d = q[:3], q[3:12].reshape(3, 3), q[12]
        nr, dn = full_accel._rotate(q[13:].reshape(n, 3).T, state[0], state[1])
        b = np.cos(d) * nr + np.sin(d) * dn
        rm = (x.T - D @ b - o[:, None]) / sig_m
        rg = (prob.gT - dn) * prob.okf / sig_g
        return (np.concatenate([rm, rg]) * np.sqrt(w)).ravel()

    q0 = np.concatenate([p, np.zeros(3 * n)])
    h = 1e-6
    J = np.stack([(residual(q0 + h * e) - residual(q0 - h * e)) / (2 * h) for e in np.eye(q0.size)], 1)
    r = residual(q0)
    Jt, Jp = J[:, :13], J[:, 13:]
    eps = full_accel._EPS_LATENT * (np.sum(p[3:12] ** 2) / sig_m ** 2 + 1 / sig_g ** 2)
    M = Jp.T @ Jp + eps * np.eye(3 * n)
    H_ref = Jt.T @ Jt - Jt.T @ Jp @ np.linalg.solve(M, Jp.T @ Jt)
    g_ref = Jt.T @ r - Jt.T @ Jp @ np.linalg.solve(M, Jp.T @ r)
    assert abs(cost - r @ r) <= 1e-12 * cost
    np.testing.assert_allclose(H, H_ref, rtol=0, atol=1e-6 * np.abs(H_ref).max())
    np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-6 * np.abs(g_ref).max())


@pytest.mark.parametrize("n", [500, 100_000])   # below and above core.arrays.median's direct size
def test_accel_direction_noise_is_the_robust_spread_of_the_rows_it_picks_to_the_bit(n):
    from compasscal.core.arrays import row_norms
    from compasscal.geometry.attitude import robust_relative_spread

    rng = np.random.default_rng(n)
    accel = np.array([0.0, 0.0, -9.80665]) + rng.normal(0, 0.05, (n, 3))
    accel[::9] = np.nan                  # rows without gravity
    accel[5::11] *= 3.0                  # rows left out by the mask (moving): not counted
    ok = np.isfinite(accel[:, 0])
    ok[5::11] = False
    spread = robust_relative_spread(row_norms(accel[ok]))
    assert full_accel.accel_direction_noise(accel, ok) == float(np.clip(spread, 1e-5, 0.2))
    assert 0.003 < spread < 0.007        # the 0.05 m/s^2 per axis noise, relative to g: 0.0051
