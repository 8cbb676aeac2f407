"""What an assumed dip does to the predicted heading error, stated apart (issue 20: an assumed term is never counted
as predicted).

Heading sees the horizontal field F cos(dip): the same parameter error, or the same radial structure left in the
field, costs about 1 / cos(dip) as much heading. Where the recording does not measure the dip (no accelerometer, or
too few quasi-static samples: ``judge.judge``) no dip is the recording's, so the prediction is stated at the upper end
of DIP_SPAN_DEG (``stated_dip``): every dip-dependent term at the dip that makes it worst over the span, so that the
figure the refusal threshold judges rests on no chosen dip inside it (stated at ``core.limits.DEFAULT_DIP_DEG`` it
predicted 1.21x too little on simulated magcal-style shots whose true dip was 66 deg, and 1.84x at 75 deg: 50 % of
300 seeds realised > 2x; referee M1: tomisuarez's residual structure 1.82 deg at 60, 3.51 at 75, 1.29 at 45). The
whole prediction over the span is stated with it, apart (``pipeline.prediction``), with how to measure the dip.
The span itself is an assumption (a site beyond it, near a magnetic pole, costs more) and is printed as such.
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
               "then measured); the site's dip from a field model (compasscal field) tells which figure of the span "
               "applies")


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


def stated_dip(dip_deg: float | None, measured: bool | None = None) -> float:
    """The dip a prediction is stated at: ``dip_deg`` where measured (``measured``, or where None: a dip other than
    DEFAULT_DIP_DEG, as ``assumed``), else DIP_SPAN_DEG's upper end."""
    known = (dip_deg is not None and dip_deg != DEFAULT_DIP_DEG) if measured is None else measured
    return float(dip_deg) if known and dip_deg is not None else DIP_SPAN_DEG[1]


def assumed(pred: dict, dip_measured: bool | None) -> bool:
    """Whether ``pred``'s dip is the assumed default: ``dip_measured`` where the caller knows, else the dip it was
    stated at being DEFAULT_DIP_DEG (``judge.judge`` states a measured dip in its place)."""
    if dip_measured is not None:
        return not dip_measured
    if "dip_measured" in pred:   # complete_prediction's record (files before it: dip_deg_assumed only)
        return not pred["dip_measured"]
    return pred.get("dip_deg_assumed") in (None, DEFAULT_DIP_DEG)


__all__ = ["DIP_SPAN_DEG", "MEASURE_DIP", "dip_span", "stated_dip", "assumed"]
