"""What an assumed dip does to the predicted heading error, stated apart (issue 20: an assumed term is never counted
as predicted).

Heading sees the horizontal field F cos(dip): the same parameter error costs about 1 / cos(dip) as much heading.
Where the recording does not measure the dip (no accelerometer, or too few quasi-static samples: ``judge.judge``)
the prediction is stated at ``core.limits.DEFAULT_DIP_DEG``; on simulated magcal-style shots (14, full model) whose
true dip was 66 deg (the tuning fixture magcal_fixture_ab's accelerometer reads 67) it then predicted 1.21x too
little (realised > 2x predicted on 23 % of 300 seeds, 15 % at the true dip) and at 75 deg 1.84x (50 %). What
the prediction would be over DIP_SPAN_DEG is therefore stated with it, apart, with how to measure the dip.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..core.limits import DEFAULT_DIP_DEG
from ..quality import figures as quality

#: the dips an assumed-dip prediction is also stated at: DEFAULT_DIP_DEG +- 15 deg, a dipole field's dip at
#: 27-62 deg latitude (tan dip = 2 tan latitude)
DIP_SPAN_DEG = (DEFAULT_DIP_DEG - 15.0, DEFAULT_DIP_DEG + 15.0)
#: how the dip is measured instead of assumed
MEASURE_DIP = ("record with an accelerometer and hold the sensor still for a moment in each attitude (the dip is "
               "then measured), or read the site's dip from a field model (compasscal field)")


def dip_span(matrix: np.ndarray, covariance: np.ndarray, field_strength: float, dip_deg: float,
             widen: Callable[[np.ndarray], np.ndarray] | None = None) -> dict:
    """The parameter part of the prediction (``{key}_from_parameters``) at each dip of DIP_SPAN_DEG, beside the
    assumed ``dip_deg`` it is stated at. ``widen(g)``: the per-attitude variance factor the prediction applies to
    the gradients ``g`` (the residuals' correlation), 1 where None."""
    out: dict = {"dip_deg": float(dip_deg), "span_deg": list(DIP_SPAN_DEG), "how_to_measure": MEASURE_DIP,
                 "term": "the site's dip, which heading sees through the horizontal field F cos(dip)"}
    for key, tilt in (("level", 0.0), ("tilt30", quality.PREDICTION_TILT_DEG)):
        values = []
        for dip in DIP_SPAN_DEG:
            g = quality.heading_error_gradient(matrix, field_strength, dip, tilt)
            var = np.einsum("ni,ij,nj->n", g, covariance, g)
            if widen is not None:
                var = var * widen(g)
            values.append(math.degrees(math.sqrt(max(float(np.max(var)), 0.0))))
        out[f"{key}_from_parameters"] = values
    return out


def assumed(pred: dict, dip_measured: bool | None) -> bool:
    """Whether ``pred``'s dip is the assumed default: ``dip_measured`` where the caller knows, else the dip it was
    stated at being DEFAULT_DIP_DEG (``judge.judge`` states a measured dip in its place)."""
    if dip_measured is not None:
        return not dip_measured
    return pred.get("dip_deg_assumed") in (None, DEFAULT_DIP_DEG)


__all__ = ["DIP_SPAN_DEG", "MEASURE_DIP", "dip_span", "assumed"]
