"""Offset-only sphere fit. Bound: Fisher information of the radial residual |m - o| - r for (o, r) (the model is
exact when the distortion is a pure scale); RMSE tolerance sqrt(chi2.ppf(0.999, 3K)/3K) x 1.08 as in test_full."""

import numpy as np
from scipy import stats

from compasscal.estimators import sphere
from compasscal.simulation import simulate

K = 30


def _bound(sim):
    b = sim.field_body
    u = b / np.linalg.norm(b, axis=1, keepdims=True)
    J = np.concatenate([u, np.ones((len(u), 1))], 1)
    return np.trace(np.linalg.inv(J.T @ J)[:3, :3]) * sim.truth.noise_std ** 2


def test_recovers_offset_and_radius():
    err2, b2, maha = [], [], []
    for seed in range(K):
        sim = simulate(500, motion="sphere", noise_std=0.3, distortion=1.2 * np.eye(3), seed=seed)
        r = sphere.fit(sim.recording.mag)
        e = r.offset - sim.truth.offset
        err2.append(e @ e)
        b2.append(_bound(sim))
        maha.append(e @ np.linalg.solve(r.covariance[:3, :3], e))
        assert abs(r.field_strength - 60.0) < 6 * r.info["radius_std"]
        np.testing.assert_allclose(r.matrix, np.eye(3))
    assert np.sqrt(np.mean(err2) / np.mean(b2)) < 1.08 * np.sqrt(stats.chi2.ppf(0.999, 3 * K) / (3 * K))
    assert stats.chi2.ppf(0.0005, 3 * K) / K < np.mean(maha) < stats.chi2.ppf(0.9995, 3 * K) / K


def test_field_strength_scales_w_and_units():
    sim = simulate(500, motion="sphere", noise_std=0.3, distortion=1.2 * np.eye(3), seed=1)
    r = sphere.fit(sim.recording.mag, field_strength=50.0)
    np.testing.assert_allclose(np.diag(r.matrix), 50.0 / r.info["radius"])
    c = sphere.fit(sim.recording.mag * 10)
    np.testing.assert_allclose(c.offset, sphere.fit(sim.recording.mag).offset * 10, rtol=1e-9)
    assert sphere.NAME == "sphere" and sphere.N_PARAMS == 4 and not sphere.NEEDS_ACCEL


def test_tilt_limited_is_usable_fallback():
    sim = simulate(1000, motion="tilt", noise_std=0.3, soft_iron=0, nonorthogonality_deg=0, seed=3)
    r = sphere.fit(sim.recording.mag)
    e = r.offset - sim.truth.offset
    assert e @ np.linalg.solve(r.covariance[:3, :3], e) < stats.chi2.ppf(0.9999, 3)
