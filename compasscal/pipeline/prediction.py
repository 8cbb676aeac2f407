"""The predicted heading error a user is shown: the parameter part the refusal threshold judges, plus what no fit
can determine from these data.

On real recordings the parameter covariance alone predicted 2-13x less than the realised error
(benchmarks/real/DIAGNOSIS.md, item 3). What it misses, largest first:

* the unknown magnetometer-to-body rotation of a sensor-frame (magnetometer-only) fit: a prior of
  MISALIGNMENT_PRIOR_DEG per axis, propagated per attitude like the parameter covariance (dW = [e_k]x W);
* the magnetometer's time lag, where it was not compensated: rms(rate) x lag for motion like the recording's;
* a simpler model's misfit (added by ``judge.add_model_misfit``); correlated residuals widen the covariance
  already (``judge.judge``).

The refusal threshold stays on the parameter part: the mounting is not something more data would fix, and a user
is told about it in a warning. Where a part cannot be predicted, ``unpredicted`` names it and a warning says why.
"""

from __future__ import annotations

import math

import numpy as np

from .. import quality
from ..geometry.rotations import skew
from ..limits import DEFAULT_DIP_DEG

#: 1-sigma prior per axis (deg) of the magnetometer-to-body rotation a sensor-frame fit cannot see: 1-2 deg of
#: misalignment are common on real boards (/work/shared/estimation-notes.md; the README's warning); the optical
#: truth of the BROAD trials shows 0.8-2.2 deg. The low end, because the prediction is a 1-sigma figure.
MISALIGNMENT_PRIOR_DEG = 1.0


def _worst_std_deg(g: np.ndarray, covariance: np.ndarray, rotation_var: np.ndarray | None) -> float:
    var = np.einsum("ni,ij,nj->n", g, covariance, g)
    if rotation_var is not None:
        var = var + rotation_var
    return float(np.degrees(np.sqrt(np.max(np.clip(var, 0, None)))))


def complete_prediction(pred: dict, matrix: np.ndarray, covariance: np.ndarray | None, field_strength: float,
                        frame: str, lag_part_deg: float | None, unpredicted: list[str]) -> dict:
    """``pred`` (the parameter and misfit parts) completed with the unknown rotation (sensor frame), the lag
    part, and the list of what could not be predicted; ``level`` / ``tilt30`` become the full figures."""
    out = dict(pred)
    misfit = out.get("from_model_misfit") or 0.0
    lag = lag_part_deg or 0.0
    out["from_lag"] = lag_part_deg
    if covariance is None:
        out["unpredicted"] = list(unpredicted)
        return out
    dip = out.get("dip_deg_assumed") or DEFAULT_DIP_DEG
    s2 = math.radians(MISALIGNMENT_PRIOR_DEG) ** 2
    for key, tilt in (("level", 0.0), ("tilt30", quality.PREDICTION_TILT_DEG)):
        g = quality.heading_error_gradient(matrix, field_strength, dip, tilt)
        rot_var = None
        if frame == "sensor":
            # each axis k of an unknown small rotation moves W by [e_k]x W; per attitude its variance adds
            rot_var = sum((g[:, 3:] @ (skew(np.eye(3)[k]) @ matrix).ravel()) ** 2 for k in range(3)) * s2
            out[f"{key}_from_unknown_rotation"] = float(np.degrees(np.sqrt(rot_var.max())))
        total = _worst_std_deg(g, covariance, rot_var)
        out[key] = float(math.sqrt(total ** 2 + misfit ** 2 + lag ** 2))
    out["misalignment_prior_deg"] = MISALIGNMENT_PRIOR_DEG if frame == "sensor" else None
    out["unpredicted"] = list(unpredicted)
    return out


def lag_part_deg(gyro_rad_s: np.ndarray | None, lag_s: float | None) -> float | None:
    """Heading error (deg, RMS) an uncompensated lag costs for motion like the recording's: rms|omega| x |lag|."""
    if gyro_rad_s is None or lag_s is None or not math.isfinite(lag_s):
        return None
    w = np.asarray(gyro_rad_s, dtype=np.float64)
    w = w[np.all(np.isfinite(w), axis=1)]
    if w.shape[0] == 0:
        return None
    return float(np.degrees(math.sqrt(float(np.mean(np.sum(w * w, axis=1)))) * abs(lag_s)))


__all__ = ["MISALIGNMENT_PRIOR_DEG", "complete_prediction", "lag_part_deg"]
