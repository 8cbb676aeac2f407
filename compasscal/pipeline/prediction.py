"""The predicted heading error a user is shown: the parameter part the refusal threshold judges, plus what no fit
can determine from these data.

On real recordings the parameter covariance alone predicted 2-13x less than the realised error
(benchmarks/real/DIAGNOSIS.md, item 3). What it misses, largest first:

* the magnetometer's time lag, which the fit compensates but no ArduPilot parameter carries: what it costs at the
  recording's rates (``pipeline.lag``), predicted but not judged by the refusal threshold;
* a simpler model's misfit (added by ``judge.add_model_misfit``); correlated residuals widen the covariance
  already (``judge.judge``);
* for the input returned as it stands (``identity``): its own held-back misfit.

These are the *predicted* heading error (``level`` / ``tilt30``), all measured on the recording, and the refusal
threshold (--max-heading-error) applies to the whole of it but the lag part (``quality.judged_heading_error_deg``). What the recording cannot tell is kept apart:

* the unknown magnetometer-to-body rotation of a sensor-frame (magnetometer-only) fit: a prior of
  MISALIGNMENT_PRIOR_DEG per axis, propagated per attitude like the parameter covariance (dW = [e_k]x W), is
  reported under ``assumed`` with what it costs and how to measure it, never counted as predicted (issue 20: it was
  91-99 % of the stated error on the BROAD trials, which made the prediction a constant);
* where a part cannot be predicted at all, ``unpredicted`` names it and a warning says why.
"""

from __future__ import annotations

import math

import numpy as np

from ..quality import figures as quality
from ..geometry.rotations import skew
from ..core.limits import DEFAULT_DIP_DEG

#: 1-sigma prior per axis (deg) of the magnetometer-to-body rotation a sensor-frame fit cannot see: 1-2 deg of
#: misalignment are common on real boards (/work/shared/estimation-notes.md; the README's warning); the optical
#: truth of the BROAD trials shows 0.8-2.2 deg. The low end, because the prediction is a 1-sigma figure.
MISALIGNMENT_PRIOR_DEG = 1.0


#: how the assumed rotation is measured instead of assumed (stated with it)
MEASURE_MISALIGNMENT = ("record with an accelerometer and hold the sensor still in several tilted attitudes (auto then "
                        "fits the rotation jointly, full-accel, and checks it on held-back samples), or compare the "
                        "heading with a known reference ('compasscal heading')")


def _worst_deg(var: np.ndarray) -> float:
    return float(np.degrees(np.sqrt(np.max(np.clip(var, 0, None)))))


def complete_prediction(pred: dict, matrix: np.ndarray, covariance: np.ndarray | None, field_strength: float,
                        frame: str, lag_part_deg: float | None, unpredicted: list[str],
                        input_misfit_deg: float | None = None) -> dict:
    """``pred`` (the parameter and misfit parts) completed with the lag part and the list of what could not be
    predicted; ``level`` / ``tilt30`` become the predicted figures: what the recording tells, nothing assumed.

    ``input_misfit_deg``: for the input returned as it stands (``identity``, kept because the fit did not beat it
    on held-back samples), what its own held-back residual costs (sqrt(2) x its field scatter, as a simpler model's
    misfit); with the fit's parameter uncertainty -- how finely this recording resolves an error of the input -- it
    is the prediction. (The fit's difference from the input as a bias over-predicted 5x on the tuning set's
    broad_01: 8.5 deg stated, 1.6 realised, since the fit is no better than the input there.)

    The unknown magnetometer-to-body rotation of a sensor-frame fit is assumed, not measured: it goes into
    ``assumed`` (its prior per axis, what it costs, the total with it, and how to measure it), never into
    ``level`` / ``tilt30``."""
    out = dict(pred)
    misfit = out.get("from_model_misfit") or 0.0
    lag = lag_part_deg or 0.0
    out["from_lag"] = lag_part_deg
    if input_misfit_deg is not None:
        out["from_input_misfit"] = input_misfit_deg
    out["unpredicted"] = list(unpredicted)
    if covariance is None:
        return out
    dip = out.get("dip_deg_assumed") or DEFAULT_DIP_DEG
    s2 = math.radians(MISALIGNMENT_PRIOR_DEG) ** 2
    assumed: dict = {}
    for key, tilt in (("level", 0.0), ("tilt30", quality.PREDICTION_TILT_DEG)):
        g = quality.heading_error_gradient(matrix, field_strength, dip, tilt)
        var = np.einsum("ni,ij,nj->n", g, covariance, g)
        extra = misfit ** 2 + lag ** 2 + (input_misfit_deg or 0.0) ** 2
        out[key] = float(math.sqrt(_worst_deg(var) ** 2 + extra))
        if frame == "sensor":
            # each axis k of an unknown small rotation moves W by [e_k]x W; per attitude its variance adds
            rot_var = sum((g[:, 3:] @ (skew(np.eye(3)[k]) @ matrix).ravel()) ** 2 for k in range(3)) * s2
            assumed[key] = _worst_deg(rot_var)
            assumed[f"{key}_with_assumed"] = float(math.sqrt(_worst_deg(var + rot_var) ** 2 + extra))
    if assumed:
        assumed.update({"misalignment_prior_deg": MISALIGNMENT_PRIOR_DEG, "term": "the rotation between the "
                        "magnetometer's and the body's (accelerometer's) axes, unknown to a magnetometer-only fit",
                        "how_to_measure": MEASURE_MISALIGNMENT})
        out["assumed"] = assumed
    return out


__all__ = ["MISALIGNMENT_PRIOR_DEG", "MEASURE_MISALIGNMENT", "complete_prediction"]
