"""Whether the attitudes observe the magnetometer-to-accelerometer rotation, and its held-back validation."""

from __future__ import annotations

import numpy as np

from compasscal.estimators import alignment, crlb
from compasscal.simulation import simulate


def _sinusoid_std_bounds(amplitude_deg: float, cycles: float) -> tuple[float, float]:
    """Bounds on the std of amplitude * sin(2 pi cycles u + phase) over u in [0, 1), any phase: over a non-whole
    number of cycles mean(cos 2x) is at most 1 / (2 pi cycles) and mean(sin x) at most 1 / (pi cycles) in size."""
    c, m = 1.0 / (2 * np.pi * cycles), 1.0 / (np.pi * cycles)
    return amplitude_deg * np.sqrt((1 - c) / 2 - m * m), amplitude_deg * np.sqrt((1 + c) / 2)


def test_observability():
    turn = simulate(1000, motion="turn", seed=0)
    sph = simulate(1000, motion="sphere", seed=0)
    tilt = simulate(1000, motion="tilt", max_tilt_deg=20, seed=0)
    assert not alignment.observability(turn.recording.accel_mps2)["rotation_observable"]
    assert alignment.observability(sph.recording.accel_mps2)["rotation_observable"]
    o = alignment.observability(tilt.recording.accel_mps2, tilt.field_body)
    assert o["rotation_observable"] and len(o["rotation_information"]) == 3
    # the tilt motion's roll and pitch are 20 deg sinusoids of 17.3 and 11.7 cycles (simulation.sensor), and the
    # accelerometer's roll/pitch of a ZYX attitude are its Euler roll/pitch: the std is 20/sqrt(2) = 14.14 deg within
    # the non-whole-cycle bounds (+-0.07 / +-0.10 deg), widened by the accelerometer noise (0.02 m/s^2 / g = 0.12 deg
    # per sample, in quadrature: < 0.001 deg) and a 0.01 deg margin for the sampled (not continuous) mean
    for key, cycles in (("roll_std_deg", 17.3), ("pitch_std_deg", 11.7)):
        lo, hi = _sinusoid_std_bounds(20.0, cycles)
        assert lo - 0.01 <= o[key] <= hi + 0.01, (key, o[key], lo, hi)
    # the information about a rotation: mean |b x g|^2 / |b|^2 = sin^2(angle(b, g)) = cos^2(dip) = 0.25 at dip 60 deg;
    # the accelerometer's direction noise (2e-3 rad) moves it by ~1e-5
    assert abs(sum(o["rotation_information"]) - np.cos(np.radians(60.0)) ** 2) < 1e-4


def _joint_bound_on(sim, rows):
    """The joint Cramér-Rao covariance (o, D row-major, dip) on ``rows`` (tests/estimators/test_crlb.py checks it
    against an independent computation)."""
    t = sim.truth
    return crlb.fisher_joint(t.offset, t.matrix, sim.field_body[rows], sim.R_body_to_ned[rows, 2, :], t.noise_std,
                             0.02 / 9.80665, t.field_strength, t.dip_deg)["covariance"][:12, :12]


def _rotation_std_rad(W, cov_D):
    """sqrt(trace) of the covariance of the rotation vector of W = D^-1 (its antisymmetric part, to first order
    about a symmetric W within +-5 % of a multiple of I), from the covariance of D's 9 entries (dW = -W dD W)."""
    A = np.zeros((3, 9))
    for k in range(9):
        dD = np.zeros(9)
        dD[k] = 1.0
        dW = -W @ dD.reshape(3, 3) @ W
        A[:, k] = 0.5 * np.array([dW[2, 1] - dW[1, 2], dW[0, 2] - dW[2, 0], dW[1, 0] - dW[0, 1]])
    return float(np.sqrt(np.trace(A @ cov_D @ A.T)))


def _dip_error_rms_rad(sim, rows, cov, h=1e-6):
    """RMS over ``rows`` of the dip-angle error a fit at the bound ``cov`` (o, D) makes: sqrt(mean_i J_i C J_i^T)
    with J_i the central-difference derivative of the calibrated sample's dip angle in (o, D)."""
    t = sim.truth
    m = sim.field_body[rows] @ t.distortion.T + t.offset   # noise-free readings
    g = sim.R_body_to_ned[rows, 2, :]
    theta0 = np.concatenate([t.offset, t.distortion.ravel()])

    def dip(theta):
        b = (m - theta[:3]) @ np.linalg.inv(theta[3:].reshape(3, 3)).T
        return np.arcsin(np.einsum("ij,ij->i", b, g) / np.linalg.norm(b, axis=1))

    J = np.stack([(dip(theta0 + d) - dip(theta0 - d)) / (2 * h) for d in h * np.eye(12)], axis=1)
    return float(np.sqrt(np.mean(np.einsum("ni,ij,nj->n", J, cov, J))))


def test_holdout_prefers_the_rotation_when_it_is_real():
    sim = simulate(3000, motion="sphere", noise_std=0.3, misalignment_deg=1.5, seed=9)
    h = alignment.holdout_dip_std(sim.recording.mag, sim.recording.accel_mps2)
    assert h["improves"] and h["n_test"] == 900 and h["rotation_deg"] > 1.0
    # without any misalignment or non-orthogonality there is nothing to gain
    sim = simulate(3000, motion="sphere", noise_std=0.3, nonorthogonality_deg=0.0, seed=9)
    h = alignment.holdout_dip_std(sim.recording.mag, sim.recording.accel_mps2)
    edges = np.linspace(0, 3000, 11).astype(int)
    test = np.zeros(3000, dtype=bool)
    for b in h["test_blocks"]:
        test[edges[b]:edges[b + 1]] = True
    cov = _joint_bound_on(sim, ~test)
    # the true rotation is 0 (a symmetric distortion): the fitted one is noise. Its size against the bound on the
    # training rows: |w|^2 <= 10.8 trace(C) fails with probability <= 0.1 % (the chi-square(1) tail, the worst case
    # for a given trace); measured 0.018 deg against sqrt(trace) 0.025 deg (seeds 0-4: ratio 0.61-1.32)
    bound_deg = np.degrees(np.sqrt(10.8) * _rotation_std_rad(sim.truth.matrix, cov[3:12, 3:12]))
    assert h["rotation_deg"] <= bound_deg, (h["rotation_deg"], bound_deg)
    # the two held-back dip stds s differ only through the two fits' parameter errors Delta (independent of the
    # held-back noise e): s_w^2 - s_wo^2 = 2 cov(e, Delta) + var(d_w) - var(d_wo), |cov(e, Delta)| <= 3 s std(Delta)
    # / sqrt(n_test) at 3 sigma; with eps the dip error RMS of a fit at the bound (both fits taken at it), std(Delta)
    # <= 2 eps, so |s_w - s_wo| <= 6 eps / sqrt(n) + eps^2 / (2 s). Measured 0.0005 deg (seeds 0-4: <= 0.0008)
    eps = np.degrees(_dip_error_rms_rad(sim, test, cov))
    s = h["dip_std_without_rotation_deg"]
    tol = 6 * eps / np.sqrt(h["n_test"]) + eps ** 2 / (2 * s)
    assert abs(h["dip_std_with_rotation_deg"] - s) <= tol, (h["dip_std_with_rotation_deg"], s, tol, eps)
