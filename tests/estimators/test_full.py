"""The magnetometer-only ellipsoid fit (offset + symmetric W).

Tolerances are derived, not tuned: over K seeds the squared offset error of an efficient estimator sums to about
bound^2 * chi^2_{3K} / (3K) (three roughly equal error components per seed), so the RMSE ratio to the Cramér-Rao
bound stays below sqrt(chi2.ppf(0.999, 3K) / 3K) with probability 0.999; we allow a further 8 % inefficiency
(geometric fits reach 1.00-1.08x on full-sphere data). Covariance checks use the Mahalanobis distance of each seed's
error under the predicted covariance: its mean over K seeds is chi^2_{dK}/K.
"""

import numpy as np
from scipy import stats

from compasscal.estimators import crlb
from compasscal.estimators import full
from compasscal.estimators._geometric import SYM_INDEX
from compasscal.simulation import simulate

K = 30


def rmse_limit(k: int, dof_per_seed: int = 3, inefficiency: float = 1.08) -> float:
    return inefficiency * np.sqrt(stats.chi2.ppf(0.999, dof_per_seed * k) / (dof_per_seed * k))


def mahalanobis_interval(k: int, d: int) -> tuple[float, float]:
    return stats.chi2.ppf(0.0005, d * k) / k, stats.chi2.ppf(0.9995, d * k) / k


def test_recovers_parameters_at_the_bound():
    err2, bound2 = [], []
    for seed in range(K):
        sim = simulate(1000, motion="sphere", noise_std=0.3, seed=seed)
        r = full.fit(sim.recording.mag, field_strength=sim.truth.field_strength)
        err2.append(np.sum((r.offset - sim.truth.offset) ** 2))
        bound2.append(crlb.hard_iron_crlb(sim, "mag")["offset_rmse_bound"] ** 2)
        S = crlb.symmetric_equivalent(sim.truth.matrix)
        np.testing.assert_allclose(r.matrix, S, atol=6 * 0.3 / 50 / np.sqrt(1000) * 10)
        assert r.converged and np.linalg.det(r.matrix) > 0 and r.frame == "sensor"
    ratio = np.sqrt(np.mean(err2) / np.mean(bound2))
    assert ratio < rmse_limit(K)


def test_covariance_matches_the_spread_over_seeds():
    d_off, d_W = [], []
    for seed in range(K):
        sim = simulate(800, motion="sphere", noise_std=0.5, seed=100 + seed)
        r = full.fit(sim.recording.mag, field_strength=sim.truth.field_strength)
        e = r.offset - sim.truth.offset
        d_off.append(e @ np.linalg.solve(r.covariance[:3, :3], e))
        S = crlb.symmetric_equivalent(sim.truth.matrix)
        idx = [3 + 3 * i + j for i, j in SYM_INDEX]
        ew = np.array([r.matrix[i, j] - S[i, j] for i, j in SYM_INDEX])
        d_W.append(ew @ np.linalg.solve(r.covariance[np.ix_(idx, idx)], ew))
    lo, hi = mahalanobis_interval(K, 3)
    assert lo < np.mean(d_off) < hi
    lo, hi = mahalanobis_interval(K, 6)
    assert lo < np.mean(d_W) < hi


def test_unit_agnostic():
    sim = simulate(1500, motion="sphere", noise_std=0.3, seed=7)
    m = sim.recording.mag
    a = full.fit(m)
    b = full.fit(m * 13.7 + 0.0)  # "counts"
    np.testing.assert_allclose(b.offset, a.offset * 13.7, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.matrix, a.matrix, rtol=1e-8, atol=1e-10)  # det-normalised: unitless
    np.testing.assert_allclose(b.field_strength, a.field_strength * 13.7, rtol=1e-9)
    np.testing.assert_allclose(b.covariance[:3, :3], a.covariance[:3, :3] * 13.7 ** 2, rtol=1e-6)
    c = full.fit(m * 1e-2, field_strength=50.0)  # gauss-like input, W carries the unit change
    d = full.fit(m, field_strength=50.0)
    np.testing.assert_allclose(c.matrix, d.matrix * 1e2, rtol=1e-8)


def test_scale_rule_without_field_strength():
    sim = simulate(1000, motion="sphere", noise_std=0.3, seed=3)
    r = full.fit(sim.recording.mag)
    assert abs(np.linalg.det(r.matrix) - 1) < 1e-9
    radius = np.exp(np.mean(np.log(np.linalg.svd(np.linalg.inv(sim.truth.matrix), compute_uv=False))))
    assert abs(r.field_strength - 50.0 * radius) < 0.05


def test_chunked_equals_unchunked():
    sim = simulate(5000, motion="sphere", noise_std=0.3, seed=11)
    a = full.fit(sim.recording.mag, chunk=10**9)
    b = full.fit(sim.recording.mag, chunk=700)
    np.testing.assert_allclose(a.offset, b.offset, atol=1e-9)
    np.testing.assert_allclose(a.matrix, b.matrix, atol=1e-11)


def test_exact_unit_sphere_radii():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(500, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    r = full.fit(v * 3.0 + [1.0, -2.0, 0.5])
    np.testing.assert_allclose(r.matrix, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(r.offset, [1.0, -2.0, 0.5], atol=1e-9)
    assert abs(r.field_strength - 3.0) < 1e-9


def test_partial_coverage_is_reported_not_hidden():
    sphere = full.fit(simulate(1000, motion="sphere", noise_std=0.3, seed=1).recording.mag, field_strength=50)
    for seed in range(5):
        sim = simulate(1000, motion="tilt", max_tilt_deg=20, noise_std=0.3, seed=seed)
        r = full.fit(sim.recording.mag, field_strength=50)
        assert r.info["jacobian_condition"] > 30 * sphere.info["jacobian_condition"]
        assert any("ill-conditioned" in w for w in r.warnings)
        pred = np.sqrt(np.trace(r.covariance[:3, :3]))
        assert pred > 20 * np.sqrt(np.trace(sphere.covariance[:3, :3]))
        # the reported uncertainty covers the actual error (chi^2_3 at 0.9999: 4.6 sigma)
        e = r.offset - sim.truth.offset
        assert e @ np.linalg.solve(r.covariance[:3, :3], e) < stats.chi2.ppf(0.9999, 3)


def test_yaw_only_turn_is_reported():
    sim = simulate(1000, motion="turn", noise_std=0.3, seed=2)
    r = full.fit(sim.recording.mag, field_strength=50)
    assert r.warnings
    assert r.info["jacobian_condition"] > 1e3 or r.info["condition_number"] > 1e3


def test_als_beats_plain_algebraic_at_large_noise_and_partial_coverage():
    als_err, plain_err, sig = [], [], []
    for seed in range(4):
        sim = simulate(10000, motion="tilt", max_tilt_deg=20, noise_std=1.0, seed=seed)
        a = full.algebraic_start(sim.recording.mag)
        p = full.algebraic_start(sim.recording.mag, als=False)
        als_err.append(np.linalg.norm(a["offset"] - sim.truth.offset))
        plain_err.append(np.linalg.norm(p["offset"] - sim.truth.offset))
        sig.append(np.sqrt(a["noise_var"]))
    assert np.median(als_err) < np.median(plain_err) / 5
    # the ALS noise estimate is consistent: std of a variance estimate from 3e4 residuals is ~1 %
    np.testing.assert_allclose(sig, 1.0, rtol=0.05)


def test_determinant_always_positive():
    for seed in range(10):
        sim = simulate(300, motion=("sphere", "tilt", "random")[seed % 3], noise_std=0.3, seed=seed)
        m = sim.recording.mag
        if seed % 2:
            m = m * np.array([1.0, 1.0, -1.0])  # mirrored axis: |W(m - o)| cannot see the sign
        r = full.fit(m)
        assert np.linalg.det(r.matrix) > 0


def test_weights():
    sim = simulate(1000, motion="sphere", noise_std=0.3, seed=4)
    a = full.fit(sim.recording.mag)
    b = full.fit(sim.recording.mag, weights=np.full(1000, 2.0))
    np.testing.assert_allclose(a.offset, b.offset, atol=1e-9)
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-6, atol=1e-14)
    w = np.ones(1000)
    w[:500] = 0
    c = full.fit(sim.recording.mag, weights=w)
    d = full.fit(sim.recording.mag[500:])
    np.testing.assert_allclose(c.offset, d.offset, atol=1e-8)


def test_module_interface():
    assert full.NAME == "full" and full.N_PARAMS == 9 and full.NEEDS_ACCEL is False
    r = full.fit(simulate(200, seed=0).recording.mag)
    for key in ("condition_number", "determinant", "jacobian_condition", "iterations"):
        assert key in r.info
    assert r.covariance.shape == (12, 12)
