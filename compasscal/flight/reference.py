"""A wandering yaw error of the logged attitude, estimated with the calibration.

The logged yaw comes from an EKF; its error wanders over tens of seconds (about a degree). A yaw error delta of the
reference turns the expected body field by delta about the vertical: to first order the expected field becomes
``b + delta(t) u`` with ``u = R_body_to_ned^T (e_down x f_ned)``. With delta(t) piecewise linear between knots
``YAW_KNOT_S`` apart and a Gaussian prior (``YAW_PRIOR_DEG`` per knot), the model stays linear: calibration
parameters theta and knot values beta solve one regularised least-squares system, whose calibration part is no
longer pulled by the wander where the heading changes within a knot interval (a yaw turn). What remains is what
no flight can tell: the mean yaw error, which a mounting rotation about the body's z axis mimics when level.
"""

from __future__ import annotations

import numpy as np

from .linear import restriction, theta_matrix

YAW_KNOT_S = 10.0
YAW_PRIOR_DEG = 2.0
IRLS_ITERATIONS = 3


def _hats(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    x = (t - t[0]) / YAW_KNOT_S
    j0 = np.floor(x).astype(np.int64)
    return j0, x - j0, int(j0.max()) + 2


def solve_with_yaw(phi: np.ndarray, b: np.ndarray, u: np.ndarray, t: np.ndarray, w_cov: np.ndarray,
                   w_start: np.ndarray, theta_start: np.ndarray, structure: str,
                   huber_delta: float, iterations: int = IRLS_ITERATIONS
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(theta, beta_rad per knot, final weights, residual (n, 3)) of the calibration with the yaw nuisance.

    Starts from the fit without it (``theta_start`` with weights ``w_start``) and reweights the coverage weights
    ``w_cov`` by Huber with ``huber_delta``."""
    m = phi.shape[1]
    T, t0 = restriction(structure, m)
    p = T.shape[1]
    j0, a, J = _hats(t)
    y = b - phi @ theta_matrix(np.zeros(p), T, t0, m)
    uu = np.einsum("ij,ij->i", u, u)
    prior = np.radians(YAW_PRIOR_DEG) ** -2
    wk = w_start.copy()
    theta = theta_start
    for _ in range(iterations):
        G = (phi * wk[:, None]).T @ phi
        H = (phi * wk[:, None]).T @ y
        X = (wk[:, None, None] * phi[:, :, None] * u[:, None, :]).reshape(-1, 3 * m)   # phi u^T per sample
        S = np.zeros((J, 3 * m))
        for lo, frac in ((j0, 1 - a), (j0 + 1, a)):
            for c in range(3 * m):
                S[:, c] += np.bincount(lo, weights=frac * X[:, c], minlength=J)
        # S[j] is (m, 3) row-major; vec(Theta) stacks columns of Theta (axis blocks): transpose each
        S_vec = S.reshape(J, m, 3).transpose(0, 2, 1).reshape(J, 3 * m)
        N_tt = T.T @ np.kron(np.eye(3), G) @ T
        N_tb = -T.T @ S_vec.T
        d = wk * uu
        N_bb = np.diag(np.bincount(j0, weights=d * (1 - a) ** 2, minlength=J)
                       + np.bincount(j0 + 1, weights=d * a ** 2, minlength=J))
        off = np.bincount(j0, weights=d * a * (1 - a), minlength=J)[:J - 1]
        N_bb += np.diag(off, 1) + np.diag(off, -1)
        uy = wk * np.einsum("ij,ij->i", u, y)
        r_b = -(np.bincount(j0, weights=uy * (1 - a), minlength=J) + np.bincount(j0 + 1, weights=uy * a, minlength=J))
        r_t = T.T @ H.T.reshape(-1)
        # the prior in the objective's units: sum w |r|^2 + (sigma_axis^2 / sigma_yaw^2) |beta|^2
        res0 = phi @ theta_matrix(theta, T, t0, m) - b
        sigma2 = float(np.sum(wk * np.sum(res0 ** 2, 1)) / (3 * np.sum(wk)))
        N = np.block([[N_tt, N_tb], [N_tb.T, N_bb + sigma2 * prior * np.eye(J)]])
        x = np.linalg.solve(N, np.concatenate([r_t, r_b]))
        theta, beta = x[:p], x[p:]
        delta = beta[j0] * (1 - a) + beta[np.minimum(j0 + 1, J - 1)] * a
        res = phi @ theta_matrix(theta, T, t0, m) - delta[:, None] * u - b
        r = np.linalg.norm(res, axis=1)
        wk = w_cov * np.minimum(1.0, huber_delta / np.maximum(r, 1e-300))
    return theta, beta, wk, res


def heldout_and_jackknife(phi, b, u, t, w_cov, w_fit, theta, structure, huber_delta, blocks, n_blocks,
                          jack_blocks, n_jack) -> tuple[np.ndarray, np.ndarray]:
    """Held-back residual norms (each of ``n_blocks`` time blocks predicted with the reference as logged by the fit
    with the yaw nuisance on the other blocks) and the delete-one-block jackknife covariance of theta."""
    m = phi.shape[1]
    T, t0 = restriction(structure, m)
    r = np.empty(phi.shape[0])
    for k in range(n_blocks):
        test = blocks == k
        th, _, _, _ = solve_with_yaw(phi, b, u, t, w_cov * ~test, w_fit * ~test, theta, structure, huber_delta, 1)
        r[test] = np.linalg.norm(phi[test] @ theta_matrix(th, T, t0, m) - b[test], axis=1)
    thetas = []
    for k in range(n_jack):
        keep = jack_blocks != k
        th, _, _, _ = solve_with_yaw(phi, b, u, t, w_cov * keep, w_fit * keep, theta, structure, huber_delta, 1)
        thetas.append(th)
    d = np.array(thetas) - np.mean(thetas, axis=0)
    return r, (n_jack - 1) / n_jack * d.T @ d
