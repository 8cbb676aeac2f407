"""The joint peer (benchmarks/peers/fang_joint.py) against simulated truth: the magnetometer-to-accelerometer rotation.

Tolerance from the noise: the intersection-angle residual r_k = asin(u_k . R h_k) - delta has, per sample, the
variance (sigma_m / F)^2 + (sigma_a / g)^2 (the magnetometer's and the accelerometer's direction noise in the plane of
the two vectors); the rotation's covariance is var(r) (J^T J)^-1 with J_k = ((R h_k) x u_k / cos(dip), -1) (rotation
and dip together), evaluated on the true attitudes. The recovered rotation must be within 6x its RMS angle.
The ellipsoid's own error (symmetric, ~ 3 sigma / sqrt(N) / F) does not enter the polar rotation to first order.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from compasscal.core.units import STANDARD_GRAVITY_MPS2  # noqa: E402
from compasscal.data.calibration import Frame  # noqa: E402
from compasscal.data.preprocess import quasi_static_mask  # noqa: E402
from compasscal.data.recording import Recording  # noqa: E402
from compasscal.geometry.rotations import polar_decomposition, rotation_angle_deg  # noqa: E402
from compasscal.simulation import simulate  # noqa: E402
from peers.fang import fit_fang  # noqa: E402
from peers.fang_joint import MIN_STATIC_SAMPLES, fit_fang_joint  # noqa: E402

N, SIGMA_M, SIGMA_A, F = 4000, 0.3, 0.02, 50.0


def rotation_tolerance_deg(sim, dip_deg: float) -> float:
    """6x the RMS angle of the rotation estimate predicted from the noise on the true attitudes."""
    static = quasi_static_mask(sim.recording)
    h = sim.field_body[static] / F
    u = sim.R_body_to_ned[static][:, 2, :]            # the NED down axis in body axes
    J = np.column_stack([np.cross(h, u) / np.cos(np.radians(dip_deg)), -np.ones(int(static.sum()))])
    var_r = (SIGMA_M / F) ** 2 + (SIGMA_A / STANDARD_GRAVITY_MPS2) ** 2
    cov = var_r * np.linalg.inv(J.T @ J)[:3, :3]
    return 6 * float(np.degrees(np.sqrt(np.trace(cov))))


@pytest.mark.parametrize("dip_deg, misalignment_deg, seed", [(60.0, 2.5, 11), (-45.0, 1.5, 12)])
def test_recovers_the_magnetometer_to_accelerometer_rotation(dip_deg, misalignment_deg, seed):
    """A 1.5-3 deg mounting rotation (on top of 2 deg non-orthogonality): the fitted W D is a scaled rotation-free
    matrix, its rotation within the noise-derived tolerance; Fang's ellipsoid alone leaves the whole rotation in;
    the fitted dip is the simulated one (northern and southern hemisphere: the sign of d)."""
    sim = simulate(N, motion="sphere", dip_deg=dip_deg, misalignment_deg=misalignment_deg, noise_std=SIGMA_M,
                   accel_noise_mps2=SIGMA_A, seed=seed)
    cal = fit_fang_joint(sim.recording)
    tol = rotation_tolerance_deg(sim, dip_deg)
    left = float(rotation_angle_deg(polar_decomposition(cal.matrix @ sim.truth.distortion)[0]))
    alone = float(rotation_angle_deg(polar_decomposition(fit_fang(sim.recording.mag, "uT").matrix
                                                         @ sim.truth.distortion)[0]))
    assert left < tol < 0.2 * alone, (left, tol, alone)
    assert cal.frame == Frame.ACCELEROMETER
    assert abs(cal.metadata["dip_deg"] - dip_deg) < tol, (cal.metadata["dip_deg"], dip_deg, tol)
    # the notes' figures: a full sphere spreads gravity widely; the fitted rotation lowers the intersection angle's
    # scatter well below what the misalignment leaves at R = I
    md = cal.metadata
    assert md["gravity_spread_deg"] > 30.0, md
    assert md["angle_rms_deg"] < 0.5 * md["angle_rms_at_identity_deg"], md


def test_refuses_without_an_accelerometer_or_quasi_static_samples():
    sim = simulate(N, motion="sphere", misalignment_deg=2.0, seed=13)
    rec = sim.recording
    with pytest.raises(ValueError, match="no accelerometer"):
        fit_fang_joint(Recording(mag=rec.mag, units=rec.units))
    spinning = rec.gyro_rad_s + 3.0      # every sample above the quasi-static rate: none is quasi-static
    with pytest.raises(ValueError, match=f"at least {MIN_STATIC_SAMPLES}"):
        fit_fang_joint(Recording(mag=rec.mag, units=rec.units, t_s=rec.t_s, accel_mps2=rec.accel_mps2,
                                 gyro_rad_s=spinning))
