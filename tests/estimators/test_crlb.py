import numpy as np
import scipy.linalg
from scipy.spatial.transform import Rotation

from compasscal.estimators import crlb
from compasscal.simulation import simulate


def _independent_joint_bound(sim, sigma_mag: float, sigma_dir: float, h: float = 1e-6) -> float:
    """The joint (magnetometer + accelerometer) hard-iron bound computed apart from ``crlb.fisher_joint``: another
    parameterisation (o, W = D^-1 row-major, dip) and another nuisance (each attitude rotated on the NED side, not
    the body side), Jacobians by central differences of the measurement model, and the full Fisher matrix of all
    13 + 3N parameters inverted densely (no Schur complement). The offset block of the inverse does not depend on
    how the other parameters are parameterised, so both must agree to the finite differences' error."""
    t = sim.truth
    R = sim.R_body_to_ned
    n = R.shape[0]
    theta0 = np.concatenate([t.offset, np.linalg.inv(t.distortion).ravel(), [np.radians(t.dip_deg)]])

    def model(theta, a):   # (n, 6) whitened: the magnetometer reading and the measured down direction
        o, W, dip = theta[:3], theta[3:12].reshape(3, 3), theta[12]
        b_ned = t.field_strength * np.array([np.cos(dip), 0.0, np.sin(dip)])   # declination 0 in simulate()
        Ri = np.einsum("nij,njk->nik", Rotation.from_rotvec(a).as_matrix(), R)
        m = np.einsum("nji,j->ni", Ri, b_ned) @ np.linalg.inv(W).T + o
        return np.concatenate([m / sigma_mag, Ri[:, 2, :] / sigma_dir], axis=1)

    a0 = np.zeros((n, 3))
    Jt = np.stack([(model(theta0 + d, a0) - model(theta0 - d, a0)) / (2 * h) for d in h * np.eye(13)], axis=2)
    Ja = np.empty((n, 6, 3))
    for k in range(3):
        d = np.zeros((n, 3))
        d[:, k] = h
        Ja[:, :, k] = (model(theta0, a0 + d) - model(theta0, a0 - d)) / (2 * h)
    info = np.zeros((13 + 3 * n, 13 + 3 * n))
    info[:13, :13] = np.einsum("nki,nkj->ij", Jt, Jt)
    info[:13, 13:] = np.einsum("nki,nkj->inj", Jt, Ja).reshape(13, 3 * n)
    info[13:, :13] = info[:13, 13:].T
    blocks = np.einsum("nki,nkj->nij", Ja, Ja)
    for i in range(n):
        info[13 + 3 * i:16 + 3 * i, 13 + 3 * i:16 + 3 * i] = blocks[i]
    unit = np.zeros((13 + 3 * n, 3))
    unit[:3] = np.eye(3)
    cov = scipy.linalg.solve(info, unit, assume_a="pos")[:3]
    return float(np.sqrt(np.trace(cov)))


def test_schur_complement_equals_normalised_residual_information():
    for motion in ("sphere", "tilt"):
        sim = simulate(500, motion=motion, noise_std=0.3, seed=1)
        a = crlb.fisher_mag_only(sim.truth.offset, sim.truth.matrix, sim.field_body, 0.3)["fisher"]
        b = crlb.fisher_schur(sim.truth.offset, sim.truth.matrix, sim.field_body, 0.3)
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(a).max())


def test_full_sphere_bound_is_three_sigma_over_root_n():
    sim = simulate(1000, motion="sphere", noise_std=0.3, seed=0)
    bd = crlb.hard_iron_crlb(sim, "mag")["offset_rmse_bound"]
    assert abs(bd / (3 * 0.3 / np.sqrt(1000)) - 1) < 0.1


def test_scaling_with_noise_and_samples():
    sim = simulate(400, motion="sphere", noise_std=0.3, seed=0)
    a = crlb.fisher_mag_only(sim.truth.offset, sim.truth.matrix, sim.field_body, 0.3)["offset_rmse_bound"]
    b = crlb.fisher_mag_only(sim.truth.offset, sim.truth.matrix, np.tile(sim.field_body, (4, 1)), 0.6)
    np.testing.assert_allclose(b["offset_rmse_bound"], a, rtol=1e-9)


def test_tilt_limited_magnetometer_only_is_ill_posed_and_the_accelerometer_fixes_it():
    sim = simulate(1000, motion="tilt", max_tilt_deg=20, noise_std=0.3, seed=0)
    mag = crlb.hard_iron_crlb(sim, "mag")
    joint = crlb.hard_iron_crlb(sim, "joint")
    assert mag["fisher_condition"] > 1e6
    # a deterministic quantity, so checked against its independent computation (above), not a band: central
    # differences with h = 1e-6 on O(1) parameters leave a relative error ~h^2 plus rounding ~1e-16 / h ~ 1e-10.
    # (Measured: 0.1812 uT here; seeds 0-9 of this scenario give 0.140-0.197 uT. The estimation notes' 0.21 uT comes
    # from a Monte-Carlo study's own draws, not from this simulate() seed, so it is not pinned here.)
    independent = _independent_joint_bound(sim, 0.3, 0.02 / 9.80665)   # hard_iron_crlb's defaults: accel 0.02 m/s^2
    np.testing.assert_allclose(joint["offset_rmse_bound"], independent, rtol=1e-6)
    assert joint["offset_rmse_bound"] < mag["offset_rmse_bound"] / 3


def test_joint_bound_below_mag_only_on_full_sphere():
    sim = simulate(1000, motion="sphere", noise_std=0.3, seed=0)
    assert crlb.hard_iron_crlb(sim, "joint")["offset_rmse_bound"] < crlb.hard_iron_crlb(sim, "mag")["offset_rmse_bound"]
