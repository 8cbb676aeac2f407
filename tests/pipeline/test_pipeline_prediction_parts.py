"""The parts of the predicted heading error add to it (referee L4): each is taken at the attitude where the total is
worst, and the gyro-measured rotation's part is computed from its own covariance, not left over from a subtraction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compasscal.estimators import full
from compasscal.geometry.rotations import skew
from compasscal.pipeline import kinematic, prediction
from compasscal.pipeline.judge import judge
from compasscal.quality import figures as quality
from compasscal.simulation import simulate

F = 50.0


def _fit(seed: int):
    rec = simulate(400, motion="sphere", seed=seed, noise_std=0.3).recording
    rec = type(rec)(mag=rec.mag, units=rec.units, t_s=rec.t_s)   # magnetometer only
    fit = full.fit(rec.mag)
    return rec, fit, judge(fit, rec, 1e9).quality["predicted_heading_error_deg"]


def _rotated(fit, seed: int, std_deg: float = 0.8):
    """A known rotation of known covariance applied as the kinematic check applies it (simulated truth of its part)."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 3))
    cov_theta = math.radians(std_deg) ** 2 * (a @ a.T / 3.0 + 0.2 * np.eye(3))
    theta = np.radians(rng.normal(scale=2.0, size=3))
    rotated = kinematic.rotated_fit(fit, theta, cov_theta)
    J = np.zeros((12, 3))
    for k in range(3):
        J[3:, k] = (-skew(np.eye(3)[k]) @ rotated.matrix).ravel()
    return rotated, J @ cov_theta @ J.T


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_rotation_part_is_its_own_covariance_and_the_parts_add_to_the_total(seed):
    rec, fit, pred = _fit(seed)
    rotated, truth = _rotated(fit, seed)
    rot_cov = prediction.rotation_covariance(rotated, fit)
    assert np.allclose(rot_cov, truth, rtol=1e-8, atol=1e-12 * np.abs(truth).max())
    assert prediction.rotation_covariance(fit, fit) is None
    meat = prediction.score_meat(rec.mag, fit.offset, fit.matrix, fit.field_strength)
    out = prediction.complete_prediction(pred, rotated.matrix, rotated.covariance, rotated.field_strength,
                                         "accelerometer", 0.3, [], meat=meat, rotation_covariance=rot_cov,
                                         dip_measured=True)
    for key, tilt in (("level", 0.0), ("tilt30", quality.PREDICTION_TILT_DEG)):
        # at the attitude where the total is worst, the rotation's part is sqrt(g' C_rot g) exactly
        g = quality.heading_error_gradient(rotated.matrix, rotated.field_strength, out["dip_deg"], tilt)
        rot = np.degrees(np.sqrt(np.einsum("ni,ij,nj->n", g, truth, g)))
        assert rot.min() - 1e-9 <= out[f"{key}_from_measured_rotation"] <= rot.max() + 1e-9
        parts = [out[f"{key}_from_parameters"], out[f"{key}_from_measured_rotation"], out[f"{key}_from_correlation"],
                 prediction.measured_misfit_deg(out, key), out["from_lag"]]
        assert math.sqrt(sum(p ** 2 for p in parts)) == pytest.approx(out[key], rel=1e-9), (key, parts, out[key])
        # the rotation's part is not the remainder: it is the same whatever else the prediction carries
        bigger = prediction.complete_prediction(pred, rotated.matrix, rotated.covariance, rotated.field_strength,
                                                "accelerometer", 3.0, [], meat=meat, rotation_covariance=rot_cov,
                                                dip_measured=True)
        assert bigger[f"{key}_from_measured_rotation"] == pytest.approx(out[f"{key}_from_measured_rotation"])


def test_without_a_rotation_the_parameter_and_correlation_parts_add_to_the_total():
    rec, fit, pred = _fit(4)
    meat = prediction.score_meat(rec.mag, fit.offset, fit.matrix, fit.field_strength)
    out = prediction.complete_prediction(pred, fit.matrix, fit.covariance, fit.field_strength, "sensor", None, [],
                                         meat=meat)
    assert "level_from_measured_rotation" not in out
    for key in ("level", "tilt30"):
        parts = [out[f"{key}_from_parameters"], out[f"{key}_from_correlation"], prediction.measured_misfit_deg(out, key)]
        assert math.sqrt(sum(p ** 2 for p in parts)) == pytest.approx(out[key], rel=1e-9)
        # the parameter part at the total's attitude is no more than its own worst over yaw (judge's figure)
        assert out[f"{key}_from_parameters"] <= pred[f"{key}_from_parameters"] * (1 + 1e-9)
