"""Whether the data support the magnetometer-to-accelerometer rotation of a full-accel fit, and what that rotation
says about the mounting.

The rotation is used only when (1) the attitudes observe it, (2) it lowers the dip-angle scatter on held-back
blocks, and (3) it is stable: fitted on the held-back check's training blocks and on all samples it agrees within
its uncertainty. On real recordings (benchmarks/real/DIAGNOSIS.md, item 2) the training and the full fit were
60-107 Mahalanobis^2 apart (several degrees, sigma 0.2-0.4 deg) where the rotation made the heading worse.
"""

from __future__ import annotations

import math

import numpy as np

from ..estimators import alignment
from ..estimators.base import FitResult
from ..geometry.rotations import polar_decomposition, rotation_vector_from_matrix
from ..data.recording import Recording

#: samples the held-back rotation check uses at most (evenly spaced in time)
HOLDOUT_MAX_SAMPLES = 200_000
#: the rotation is used only if it lowers the held-back dip-angle std by at least this share
ROTATION_HOLDOUT_GAIN = 0.0
#: the rotation fitted on the training blocks and on all samples must agree: Mahalanobis distance^2 of the
#: rotation-vector difference below the chi2 (3 dof) 99 % point
ROTATION_STABILITY_CHI2 = 11.34
#: step of the numerical Jacobian of polar(W) (W is O(1): relative step well above rounding, far below sigma)
_JACOBIAN_STEP = 1e-6


def rotation_vector_covariance(matrix: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """3x3 covariance of the rotation vector of polar(W), from the 12x12 (offset, W row-major) covariance through
    a numerical Jacobian (nine polar decompositions)."""
    R0 = polar_decomposition(matrix)[0]
    J = np.zeros((3, 9))
    for i in range(9):
        d = np.zeros(9)
        d[i] = _JACOBIAN_STEP
        R = polar_decomposition(matrix + d.reshape(3, 3))[0]
        J[:, i] = rotation_vector_from_matrix(R @ R0.T) / _JACOBIAN_STEP
    return J @ covariance[3:, 3:] @ J.T


def stability(train: FitResult, every: FitResult, inflation: float = 1.0) -> dict:
    """Angle (deg) and Mahalanobis^2 between the rotations of two fits; ``inflation`` widens the covariance of
    the training fit as the pipeline widened the full fit's (correlated residuals)."""
    d = rotation_vector_from_matrix(polar_decomposition(train.matrix)[0] @ polar_decomposition(every.matrix)[0].T)
    if train.covariance is None or every.covariance is None:
        return {"train_vs_all_deg": float(np.degrees(np.linalg.norm(d))), "mahalanobis2": float("inf")}
    cov = inflation * rotation_vector_covariance(train.matrix, train.covariance) + \
        rotation_vector_covariance(every.matrix, every.covariance)
    try:
        m2 = float(d @ np.linalg.solve(cov, d))
    except np.linalg.LinAlgError:
        m2 = float("inf")
    return {"train_vs_all_deg": float(np.degrees(np.linalg.norm(d))), "mahalanobis2": m2}


def rotation_supported(rec: Recording, static: np.ndarray, joint: FitResult, inflation: float = 1.0,
                       train_fits: dict | None = None) -> tuple[bool, str, dict]:
    """Whether the data support the rotation of the joint fit ``joint`` (fitted on all samples): observable,
    validated on held-back samples, stable. Always checked, also when the magnetometer-only fit is refused:
    an unvalidated rotation is never used. ``train_fits`` (a dict) receives the held-back check's fits on the
    training blocks of ``rec`` itself (``"rows"``: their mask; ``"full-accel"``, ``"full"``: the fits, as the
    pipeline's own fit of either model on those rows makes them), where it made them on every row."""
    assert rec.accel_mps2 is not None  # a joint fit exists only with an accelerometer
    accel = np.where(static[:, None], rec.accel_mps2, np.nan)
    obs = alignment.observability(rec.accel_mps2[static])
    info: dict = {"observability": {k: v for k, v in obs.items() if k in (
        "eigenvalues", "roll_std_deg", "pitch_std_deg", "rotation_observable")}}
    if not obs.get("rotation_observable", False):
        return False, (f"the attitudes do not observe it (gravity directions span too little: eigenvalues "
                       f"{', '.join(f'{e:.3f}' for e in obs['eigenvalues'])})"), info
    # the check compares two fits on held-back blocks; beyond HOLDOUT_MAX_SAMPLES evenly spaced ones decide it as well
    stride = max(1, math.ceil(len(rec) / HOLDOUT_MAX_SAMPLES))
    hold = alignment.holdout_dip_std(rec.mag[::stride], accel[::stride])
    if train_fits is not None and stride == 1:
        train_fits.update({"rows": hold["train"], "full-accel": hold["fit_with_rotation"],
                           "full": hold["fit_without_rotation"]})
    info["holdout"] = {k: hold[k] for k in ("dip_std_with_rotation_deg", "dip_std_without_rotation_deg",
                                             "improves", "rotation_deg", "n_train", "n_test")}
    gain = 1 - hold["dip_std_with_rotation_deg"] / hold["dip_std_without_rotation_deg"]
    info["holdout"]["gain"] = gain
    if not gain > ROTATION_HOLDOUT_GAIN:
        return False, (f"on held-back samples it makes the dip-angle std worse "
                       f"({hold['dip_std_with_rotation_deg']:.3f} vs {hold['dip_std_without_rotation_deg']:.3f} deg"
                       f" without it; the rotation fitted on the other "
                       f"{100 * (1 - alignment.HOLDOUT_FRACTION):.0f} % of the samples: {hold['rotation_deg']:.2f} "
                       "deg)"), info
    stable = stability(hold["fit_with_rotation"], joint, inflation)
    info["stability"] = stable
    if not stable["mahalanobis2"] < ROTATION_STABILITY_CHI2:
        return False, (f"it is not stable: fitted on {100 * (1 - alignment.HOLDOUT_FRACTION):.0f} % of the samples "
                       f"and on all of them it differs by {stable['train_vs_all_deg']:.2f} deg, "
                       f"{math.sqrt(stable['mahalanobis2']):.1f} sigma (Mahalanobis^2 > {ROTATION_STABILITY_CHI2:g})"
                       ), info
    return True, "", info


def mounting(matrix: np.ndarray, dip_deg: float | None) -> tuple[dict, str | None]:
    """The mounting figures of an accelerometer-frame W (``quality["mounting"]``) and the note to give: for a
    reflection, the one naming the axis mapping; for a rotation away from NONE, the mounting and how a mirrored
    axis would look (a proper rotation of ~180 deg with the dip's sign reversed -- only the site's inclination can
    tell the two apart)."""
    from ..geometry.orientations import classify_matrix   # here: its table of 85 orientations (~8 ms to import)
    # is needed only where an accelerometer-frame W is handed out, not by every calibrate (issue 23)

    info = classify_matrix(matrix)
    figures = {"rotation_deg": info.angle_deg, "nearest_orientation": info.nearest.value,
               "nearest_orientation_name": info.nearest.name, "from_nearest_deg": info.residual_deg,
               "reflection": info.reflection}
    dip = f" (fitted dip {dip_deg:+.1f} deg)" if dip_deg is not None else ""
    if info.reflection:
        return figures, info.describe() + dip
    if info.nearest.value == 0:
        return figures, None
    return figures, (f"{info.describe()}: if the sensor is not mounted so, an axis is mirrored -- that fits as a "
                     f"rotation near 180 deg with the dip's sign reversed{dip}; the dip must have the sign of the "
                     "site's inclination (positive in the northern magnetic hemisphere): check the axis mapping "
                     "(--axes / --accel-axes) and the accelerometer's sign (--accel-sign)")


__all__ = ["HOLDOUT_MAX_SAMPLES", "ROTATION_HOLDOUT_GAIN", "ROTATION_STABILITY_CHI2", "rotation_vector_covariance",
           "stability", "rotation_supported", "mounting"]
