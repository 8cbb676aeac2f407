"""Cramér-Rao bounds for the hard-iron offset (and the other calibration parameters).

Measurement model: ``m_i = D b_i + o + e_i``, ``e_i ~ N(0, sigma^2 I)``, with the true body field ``b_i`` on the
sphere of radius F; every sample's field direction (or, with an accelerometer, its whole attitude) is an unknown
nuisance parameter.

**Magnetometer only** (``fisher_mag_only``). Parameters theta = (o, S) with S the symmetric 3x3 (6 entries) that
|W (m - o)| = |S (m - o)| leaves identifiable (W = Q S, polar decomposition; Q is invisible to the magnetometer)
and F fixed: 9 parameters. Per sample the unknowns are (theta, v_i), v_i two angles of the direction. The Fisher
information of the Gaussian model is ``(1/sigma^2) [J_t J_v]^T [J_t J_v]`` with ``J_t = dm/dtheta`` (3 x 9) and
``J_v = dm/dv`` (3 x 2). Eliminating the nuisance by the Schur complement leaves
``(1/sigma^2) J_t^T (I - P_v) J_t`` with P_v the projector on span(J_v), the tangent plane of the ellipsoid at m.
Its orthogonal complement is the unit normal ``n = S^T u / |S^T u|`` (``u = b/|b|``), so the per-sample information
is ``(1/sigma^2) (n^T J_t)^T (n^T J_t)``. With ``phi(m, theta) = |S (m - o)| - F``, the identity
``phi(m(theta, v), theta) = 0`` differentiated in theta gives ``grad_m phi . J_t + d phi / d theta = 0`` and
``grad_m phi = S^T u = |S^T u| n``, so ``n^T J_t = -(d phi / d theta) / |S^T u| = -d r / d theta`` for the
normalised residual ``r = (|S (m - o)| - F) / |S^T u|`` (at r = 0). Hence the information equals that of the normalised radial residual, exactly
at the truth (not only asymptotically); ``fisher_mag_only`` uses that form and ``fisher_schur`` checks it.

**Magnetometer + accelerometer** (``fisher_joint``). Per sample the attitude (3 angles) is the nuisance; the
measurements are m_i (sigma_m per axis) and the gravity direction ghat_i (tangential noise sigma_g per axis, i.e.
accel noise / g). Parameters (o, D 9 entries, dip), F fixed: 13. The per-sample information is again the Schur
complement ``J_t^T (I - J_a (J_a^T J_a)^-1 J_a^T) J_t`` of the whitened 6-row Jacobian with respect to the attitude
block J_a (``dm/dphi = D [b]x``, ``dg/dphi = [g]x`` for a body-frame rotation phi).

The bound on the hard-iron RMSE is ``sqrt(trace(inv(I)[:3, :3]))`` (it does not depend on how the other
parameters are parameterised).
"""

from __future__ import annotations

import numpy as np

from ._geometric import SYM_INDEX, sqrtm_psd


def _skew(v):
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1), np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def _bound(fisher: np.ndarray) -> dict:
    lam = np.linalg.eigvalsh(fisher)
    cond = float(lam[-1] / lam[0]) if lam[0] > 0 else float("inf")
    cov = np.linalg.pinv(fisher, rcond=1e-15, hermitian=True) if not np.isfinite(cond) or cond > 1e15 \
        else np.linalg.inv(fisher)
    off = cov[:3, :3]
    return {"fisher": fisher, "covariance": cov, "fisher_condition": cond,
            "offset_std": np.sqrt(np.clip(np.diag(off), 0, None)),
            "offset_rmse_bound": float(np.sqrt(max(np.trace(off), 0.0)))}


def symmetric_equivalent(matrix: np.ndarray) -> np.ndarray:
    """S = sqrt(W^T W): the symmetric matrix with |S y| = |W y| for every y."""
    return sqrtm_psd(matrix.T @ matrix)[0]


def fisher_mag_only(offset, matrix, field_body, sigma: float) -> dict:
    """Fisher information (9x9, params (o, S sym)) and the hard-iron bound, magnetometer-only, F fixed.

    ``field_body`` (N, 3): true body-frame field b_i (|b_i| = F); ``matrix``: the true W (= D^-1)."""
    W = np.asarray(matrix, dtype=np.float64)
    S = symmetric_equivalent(W)
    b = np.asarray(field_body, dtype=np.float64)
    y = b @ np.linalg.inv(W).T  # m - o (noise-free)
    bs = y @ S.T  # = Q^T b, same norm
    nb = np.linalg.norm(bs, axis=1)
    u = bs / nb[:, None]
    a = u @ S
    na = np.linalg.norm(a, axis=1)
    # at the truth r = 0, so dr/dtheta = d|S(m-o)|/dtheta / |S^T u|
    J = np.empty((b.shape[0], 9))
    J[:, :3] = -a / na[:, None]
    for col, (k, l) in enumerate(SYM_INDEX):
        v = u[:, k] * y[:, l] + (u[:, l] * y[:, k] if k != l else 0.0)
        J[:, 3 + col] = v / na
    out = _bound(J.T @ J / sigma ** 2)
    out["params"] = "offset(3), S symmetric(6); F fixed"
    return out


def fisher_schur(offset, matrix, field_body, sigma: float) -> np.ndarray:
    """The same information as ``fisher_mag_only`` computed directly by the Schur complement of the per-sample
    direction block (a check of the derivation in the module docstring)."""
    W = np.asarray(matrix, dtype=np.float64)
    S = symmetric_equivalent(W)
    Sinv = np.linalg.inv(S)
    b = np.asarray(field_body, dtype=np.float64) @ (S @ np.linalg.inv(W)).T  # = Q^T b: m - o = S^-1 bs
    n = b.shape[0]
    Jt = np.zeros((n, 3, 9))
    Jt[:, :, :3] = np.eye(3)
    for col, (k, l) in enumerate(SYM_INDEX):
        E = np.zeros((3, 3))
        E[k, l] = 1.0
        E[l, k] = 1.0
        Jt[:, :, 3 + col] = -(b @ (Sinv @ E @ Sinv).T)  # d(S^-1 b)/dS_kl at fixed b
    Jv = np.einsum("ij,njk->nik", Sinv, _skew(b))  # rank 2 (rotation about b is null)
    P = np.einsum("nij,njk,nlk->nil", Jv, np.linalg.pinv(np.einsum("nji,njk->nik", Jv, Jv)), Jv)
    Ipp = np.einsum("nki,nkl,nlj->ij", Jt, np.eye(3) - P, Jt)
    return Ipp / sigma ** 2


def fisher_joint(offset, matrix, field_body, gravity_body, sigma_mag: float, sigma_grav: float,
                 field_strength: float, dip_deg: float) -> dict:
    """Fisher information (13x13, params (o, D row-major, dip)) and the hard-iron bound for the joint model.

    ``gravity_body`` (N, 3): true unit 'down' vectors in the body frame; ``sigma_grav``: gravity-direction noise
    (rad per tangential axis, = accel noise / g). F fixed."""
    W = np.asarray(matrix, dtype=np.float64)
    D = np.linalg.inv(W)
    fisher = np.zeros((13, 13))
    bb = np.asarray(field_body, dtype=np.float64)
    gg = np.asarray(gravity_body, dtype=np.float64)
    for i in range(0, bb.shape[0], 65536):  # chunks: memory stays flat for 1e6 samples
        fisher += _joint_chunk(D, bb[i:i + 65536], gg[i:i + 65536], sigma_mag, sigma_grav, field_strength, dip_deg)
    out = _bound((fisher + fisher.T) / 2)
    out["params"] = "offset(3), D row-major(9), dip; F fixed"
    return out


def _joint_chunk(D, b, g, sigma_mag, sigma_grav, field_strength, dip_deg):
    g = g / np.linalg.norm(g, axis=1, keepdims=True)
    n = b.shape[0]
    dip = np.radians(dip_deg)
    F = float(field_strength)
    # d b / d dip at fixed attitude: F * A (-sin d, 0, cos d); A e1 = (b/F - sin d g)/cos d, A e3 = g
    north = (b / F - np.sin(dip) * g) / np.cos(dip)
    db = F * (-np.sin(dip) * north + np.cos(dip) * g)
    Jt = np.zeros((n, 6, 13))
    Jt[:, :3, :3] = np.eye(3) / sigma_mag
    for r in range(3):
        Jt[:, r, 3 + 3 * r:6 + 3 * r] = b / sigma_mag
    Jt[:, :3, 12] = db @ D.T / sigma_mag
    Ja = np.zeros((n, 6, 3))
    Ja[:, :3, :] = np.einsum("ij,njk->nik", D, _skew(b)) / sigma_mag
    Ja[:, 3:, :] = _skew(g) / sigma_grav
    M = np.einsum("nki,nkj->nij", Ja, Ja)
    C = np.einsum("nki,nkj->nij", Jt, Ja)
    return np.einsum("nki,nkj->ij", Jt, Jt) - np.einsum("nia,nab,njb->ij", C, np.linalg.inv(M), C)


def hard_iron_crlb(sim, model: str = "mag", *, sigma: float | None = None, sigma_accel_dir: float | None = None,
                   accel_noise_mps2: float = 0.02, g: float = 9.80665) -> dict:
    """Bound for a ``compasscal.simulation.Simulation``: ``model`` "mag" (full ellipsoid, magnetometer only) or
    "joint" (with accelerometer). ``sigma`` defaults to the simulation's noise, the gravity-direction noise to
    accel_noise / g (the simulator's default accel noise 0.02 m/s^2)."""
    t = sim.truth
    sigma = t.noise_std if sigma is None else sigma
    if model == "mag":
        return fisher_mag_only(t.offset, t.matrix, sim.field_body, sigma)
    if model == "joint":
        sg = accel_noise_mps2 / g if sigma_accel_dir is None else sigma_accel_dir
        gb = sim.R_body_to_ned[:, 2, :]  # R^T e3: NED down in the body frame
        return fisher_joint(t.offset, t.matrix, sim.field_body, gb, sigma, sg, t.field_strength, t.dip_deg)
    raise ValueError(f"unknown model {model!r}: use 'mag' or 'joint'")
