"""The in-flight fit's uncertainty: the covariance of its parameters (white-noise formula widened for correlated
residuals, plus a block jackknife that sees the logged yaw's wander), propagated to (offset, W) and to heading."""

from __future__ import annotations

from typing import Any

import numpy as np

from .linear import features, moments, normal_matrix, restriction, rows_jacobian, solve_moments, unpack

JACKKNIFE_BLOCKS = 10          # time blocks of the jackknife covariance


def inflation(res: np.ndarray) -> float:
    """n / n_eff from the lag-1 autocorrelation of the residual (AR(1) approximation), at least 1."""
    r = res - res.mean(axis=0)
    den = float(np.sum(r * r))
    rho = float(np.clip(np.sum(r[1:] * r[:-1]) / den, 0.0, 0.999)) if den > 0 else 0.0
    return (1 + rho) / (1 - rho)


def jackknife(prob, structure: str, w: np.ndarray) -> np.ndarray:
    """Delete-one-block jackknife covariance of theta over JACKKNIFE_BLOCKS time blocks (``block_jackknife``): it
    sees errors that are correlated in time (the logged yaw wanders over tens of seconds), which the white-noise
    formula does not."""
    T, t0 = restriction(structure, prob.m)
    blocks = np.minimum((np.arange(prob.phi.shape[0]) * JACKKNIFE_BLOCKS) // prob.phi.shape[0],
                        JACKKNIFE_BLOCKS - 1)
    G, H, _, _ = moments(prob.phi, prob.b, w, blocks, JACKKNIFE_BLOCKS)
    theta = solve_moments(G.sum(0), H.sum(0), T, t0)
    thetas = np.array([solve_moments(G.sum(0) - G[k], H.sum(0) - H[k], T, t0) for k in range(JACKKNIFE_BLOCKS)])
    return block_jackknife(thetas, theta, G, T)


def block_jackknife(thetas: np.ndarray, theta: np.ndarray, G: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Leverage-corrected delete-one-block jackknife covariance of theta from the fits ``thetas`` (K, p) leaving
    each block out, the full fit ``theta`` and the blocks' moments ``G`` (K, m, m).

    With N = sum_k N_k (N_k the block's normal matrix) and e_k its weighted residual, deleting block k moves the
    least-squares fit by d_k = theta_(-k) - theta = -(N - N_k)^-1 X_k^T e_k. The plain jackknife,
    (K-1)/K sum (d_k - mean)(d_k - mean)^T, is the cluster-robust sandwich with each block's residual scaled by
    (I - H_kk)^-1 (CR3, the block analogue of HC3): it over-states the variance where a block has high leverage
    (H_kk = X_k N^-1 X_k^T; at low attitude coverage the few tilted blocks determine the soft iron). The
    leverage-corrected form scales the residual by (I - H_kk)^-1/2 instead (CR2, Bell & McCaffrey 2002, the block
    analogue of MacKinnon & White's 1985 HC2, unbiased under independent blocks of white errors). In parameter
    space, with B_k = N^-1/2 N_k N^-1/2 (the block's leverage A_k, whose non-zero eigenvalues are those of
    H_kk): N^1/2 d_k = -(I - B_k)^-1 N^-1/2 X_k^T e_k, so e_k' = N^-1/2 (I - B_k)^1/2 N^1/2 d_k =
    -N^-1/2 (I - B_k)^-1/2 N^-1/2 X_k^T e_k (push-through: Z^T f(Z Z^T) = f(Z^T Z) Z^T, Z = X_k N^-1/2) is
    N^-1 X_k^T (I - H_kk)^-1/2 e_k, each block's CR2 influence, and the covariance is sum e_k' e_k'^T (CR2
    itself: not centred, no (K-1)/K, which would bias it low). Where every B_k is small the two agree; tests:
    ``test_block_jackknife``."""
    N = normal_matrix(G.sum(0), T)
    ev, V = np.linalg.eigh((N + N.T) / 2)
    ev = np.clip(ev, ev.max() * 1e-15, None)
    half, minus_half = V @ np.diag(np.sqrt(ev)) @ V.T, V @ np.diag(1 / np.sqrt(ev)) @ V.T
    e = []
    for k in range(thetas.shape[0]):
        B = minus_half @ normal_matrix(G[k], T) @ minus_half
        lb, Vb = np.linalg.eigh((B + B.T) / 2)
        S = Vb @ np.diag(np.sqrt(np.clip(1 - lb, 0, 1))) @ Vb.T
        e.append(minus_half @ S @ half @ (thetas[k] - theta))
    d = np.array(e)
    return d.T @ d


def _flat(theta, structure, with_signal, R0) -> np.ndarray:
    W1, o1, c1 = unpack(theta, structure, with_signal)
    return np.concatenate([R0.T @ o1, (W1 @ R0).ravel(), R0.T @ c1])


def propagate(theta, cov_theta, structure, with_signal, R0) -> tuple[np.ndarray, np.ndarray]:
    """12x12 covariance of (offset, W row-major) and the std of c, by a central-difference Jacobian."""
    step = 1e-6 * np.maximum(np.abs(theta), 1.0)
    cols = []
    for i in range(theta.size):
        dv = np.zeros(theta.size)
        dv[i] = step[i]
        cols.append((_flat(theta + dv, structure, with_signal, R0) - _flat(theta - dv, structure, with_signal, R0))
                    / (2 * step[i]))
    J = np.column_stack(cols)
    cov = J @ cov_theta @ J.T
    return cov[:12, :12], np.sqrt(np.clip(np.diag(cov)[12:], 0, None))


def heading_error_deg(cov_theta, structure, with_signal, b, s, W1, o1, c1) -> float:
    """RMS heading error over 36 level headings from the parameter covariance: the calibrated field's error
    perpendicular to the horizontal field, over the horizontal intensity."""
    h = float(np.mean(np.hypot(b[:, 0], b[:, 1])))
    z = float(np.mean(b[:, 2]))
    psi = np.radians(np.arange(0, 360, 10))
    b_body = np.column_stack([h * np.cos(psi), -h * np.sin(psi), np.full(psi.size, z)])
    s_mean = np.full(psi.size, float(np.mean(s))) if with_signal and s is not None else None
    raw1 = b_body @ np.linalg.inv(W1).T + o1 + (0.0 if s_mean is None else s_mean[:, None] * c1)
    phi = features(raw1, s_mean)
    T, _ = restriction(structure, phi.shape[1])
    A = rows_jacobian(phi, T)
    perp = np.column_stack([np.sin(psi), np.cos(psi), np.zeros(psi.size)])   # horizontal, perpendicular to b
    g = np.einsum("ni,nip->np", perp, A)
    var = np.einsum("np,pq,nq->n", g, cov_theta, g)
    return float(np.degrees(np.sqrt(np.mean(var)) / h))


def parameter_covariance(phi: np.ndarray, b: np.ndarray, theta: np.ndarray, structure: str, w: np.ndarray,
                         res: np.ndarray, jack: np.ndarray) -> np.ndarray:
    """Covariance of theta: sigma^2 (sum w A^T A)^-1 widened for the residuals' correlation in time, plus the
    jackknife ``jack``: it sees errors correlated over seconds (a wandering EKF yaw) that the formula does not, but
    with 10 blocks it is itself uncertain (9 degrees of freedom), so the sum of both is stated."""
    T, _ = restriction(structure, phi.shape[1])
    one = np.zeros(phi.shape[0], dtype=np.int64)
    G, _, _, _ = moments(phi, b, w, one, 1)
    dof = max(3 * phi.shape[0] - theta.size, 1)
    sigma2 = float(np.sum(w * np.sum(res ** 2, 1)) / dof)
    return sigma2 * np.linalg.pinv(normal_matrix(G[0], T)) * inflation(res) + jack


def lag_covariance(phi: np.ndarray, b_before: np.ndarray, b_after: np.ndarray, step_s: float, structure: str,
                   w: np.ndarray, lag_std_s: float) -> np.ndarray:
    """What the measured lag's error adds to theta's covariance: g g^T lag_std_s^2, g = d theta / d lag, the fit
    (weights ``w``) against the expected field ``b_before`` / ``b_after`` at the lag -+ ``step_s``, differenced.

    The fit's residual and its jackknife do not see it: the parameters are fitted at the lag found, and the lag's
    error turns the expected field by lag error x yaw rate, a yaw error with the flight's mean turn rate in it,
    which the mounting rotation about z takes in. With the logged yaw's wander modelled its knots took it up; left
    out (``fit.wander_kept``), simulated wander-free flights (seeds 0-7) realised 1.94x the predicted heading
    variance, 1.15x when fitted at their true lag."""
    T, t0 = restriction(structure, phi.shape[1])
    one = np.zeros(phi.shape[0], dtype=np.int64)
    thetas = []
    for b in (b_before, b_after):
        G, H, _, _ = moments(phi, b, w, one, 1)
        thetas.append(solve_moments(G[0], H[0], T, t0))
    g = (thetas[1] - thetas[0]) / (2 * step_s)
    return np.outer(g, g) * lag_std_s ** 2


#: the lag step (s) of the fitted parameters' derivative by the lag (``lag_covariance``)
LAG_STEP_S = 0.005


def lag_term(samples, phi: np.ndarray, fit_at: float, structure: str, w: np.ndarray,
             lag: dict[str, Any]) -> np.ndarray | float:
    """The measured lag's error in theta's covariance (``lag_covariance``; ``samples``: the fit's
    ``samples.FlightSamples``): its jackknife variance where it is resolved; where it is not (fitted at 0), the
    mean square error of 0 as the lag by the unresolved candidates (estimate^2 + variance, the larger of the two:
    the residual search shrinks to 0 under white attitude noise, ``lag``). Simulated wander-free seed 3 (true lag
    4.3 ms, unresolved): derivative match 2.8 +- 1.0 ms. 0 without either."""
    var = float(lag.get("std_s", np.nan)) ** 2 if lag.get("estimated") else max(
        (float(v) ** 2 + float(sd) ** 2 for v, sd in lag.get("unresolved_s", {}).values() if np.isfinite(sd)),
        default=np.nan)
    if not np.isfinite(var):
        return 0.0
    return lag_covariance(phi, samples.expected_body(fit_at - LAG_STEP_S), samples.expected_body(fit_at + LAG_STEP_S),
                          LAG_STEP_S, structure, w, np.sqrt(var))


__all__ = ["JACKKNIFE_BLOCKS", "inflation", "jackknife", "block_jackknife", "propagate", "heading_error_deg",
           "parameter_covariance", "lag_covariance", "LAG_STEP_S", "lag_term"]
