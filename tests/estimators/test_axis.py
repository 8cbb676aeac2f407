"""Axis-aligned ellipsoid (the paper's eq. (6)). Parameters checked by Mahalanobis distance under the predicted
covariance (mean over K seeds ~ chi^2_{dK}/K, two-sided 0.999 interval)."""

import numpy as np
from scipy import stats

from compasscal.estimators import axis
from compasscal.simulation import simulate

K = 30


def test_recovers_offset_and_scales():
    m_off, m_sc = [], []
    for seed in range(K):
        D = np.diag([1.1, 0.9, 1.03])
        sim = simulate(600, motion="sphere", noise_std=0.3, distortion=D, seed=seed)
        r = axis.fit(sim.recording.mag, field_strength=50.0)
        e = r.offset - sim.truth.offset
        m_off.append(e @ np.linalg.solve(r.covariance[:3, :3], e))
        idx = [3, 7, 11]
        es = np.diag(r.matrix) - np.diag(sim.truth.matrix)
        m_sc.append(es @ np.linalg.solve(r.covariance[np.ix_(idx, idx)], es))
        assert np.count_nonzero(r.matrix - np.diag(np.diag(r.matrix))) == 0
    lo, hi = stats.chi2.ppf(0.0005, 3 * K) / K, stats.chi2.ppf(0.9995, 3 * K) / K
    assert lo < np.mean(m_off) < hi
    assert lo < np.mean(m_sc) < hi


def test_paper_counts_and_units():
    sim = simulate(2000, motion="sphere", field_strength=1.0, offset=(18.5, 18.0, -43.5),
                   distortion=np.diag([471.5, 504.0, 504.5]), noise_std=1.5, units="counts", seed=0)
    r = axis.fit(sim.recording.mag, field_strength=1.0)
    np.testing.assert_allclose(r.offset, [18.5, 18.0, -43.5], atol=6 * np.sqrt(np.diag(r.covariance)[:3]).max())
    np.testing.assert_allclose(r.info["scale_factors"], [471.5, 504.0, 504.5], rtol=2e-3)
    r2 = axis.fit(sim.recording.mag / 471.5, field_strength=1.0)
    np.testing.assert_allclose(r2.offset * 471.5, r.offset, rtol=1e-8)
    assert axis.NAME == "axis" and axis.N_PARAMS == 6 and not axis.NEEDS_ACCEL
    r3 = axis.fit(sim.recording.mag)
    assert abs(np.linalg.det(r3.matrix) - 1) < 1e-9
