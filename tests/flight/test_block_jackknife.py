"""The leverage-corrected block jackknife (``uncertainty.block_jackknife``) against a known covariance."""

from __future__ import annotations

import numpy as np

from compasscal.flight.linear import moments, restriction, solve_moments
from compasscal.flight.uncertainty import block_jackknife

K, PER, REPS = 10, 40, 400


def _problem(rng):
    # the "iron" structure's features (raw, 1): two blocks carry most of the tilt (low attitude coverage), so their
    # leverage is high and the plain delete-block jackknife (CR3-like) over-states the variance
    n = K * PER
    scale = np.where(np.arange(n) // PER < 2, 1.0, 0.15)
    raw = rng.normal(size=(n, 3)) * scale[:, None] + np.array([20.0, 0.0, 40.0])
    return np.column_stack([raw, np.ones(n)])


def test_corrected_jackknife_unbiased_where_the_plain_one_is_not():
    rng = np.random.default_rng(7)
    phi = _problem(rng)
    T, t0 = restriction("iron", phi.shape[1])
    blocks = np.arange(phi.shape[0]) // PER
    w = np.ones(phi.shape[0])
    Theta = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-20.0, 0.0, -40.0]])
    sigma = 0.5
    thetas_full, plain, corrected = [], [], []
    for _ in range(REPS):
        b = phi @ Theta + sigma * rng.normal(size=(phi.shape[0], 3))
        G, H, _, _ = moments(phi, b, w, blocks, K)
        theta = solve_moments(G.sum(0), H.sum(0), T, t0)
        out = np.array([solve_moments(G.sum(0) - G[k], H.sum(0) - H[k], T, t0) for k in range(K)])
        d = out - out.mean(0)
        plain.append((K - 1) / K * d.T @ d)
        corrected.append(block_jackknife(out, theta, G, T))
        thetas_full.append(theta)
    truth = np.cov(np.array(thetas_full).T)        # the fit's actual spread over the replicates
    idx = np.arange(6)                             # the symmetric W: what the tilted blocks determine
    ratio_plain = np.trace(np.mean(plain, 0)[np.ix_(idx, idx)]) / np.trace(truth[np.ix_(idx, idx)])
    ratio_new = np.trace(np.mean(corrected, 0)[np.ix_(idx, idx)]) / np.trace(truth[np.ix_(idx, idx)])
    # the empirical truth's trace carries ~ sqrt(2 / REPS) = 7 % relative error, the mean estimate's a few % more:
    # 3 x 0.1 = 0.3 about 1 for the corrected one; the plain one is conservative beyond that
    print(ratio_plain, ratio_new)
    assert abs(ratio_new - 1) <= 0.3, ratio_new
    assert ratio_plain > 1.3, ratio_plain
