"""Leave it as it is? Does the chosen fit beat the input as logged on held-back samples?

A recording that is already calibrated (BROAD: by its maker) can be made worse by a fit that absorbs what is not
hard or soft iron (dynamics, timing, a non-uniform field). auto compares the chosen model, fitted on 7 of 10 blocks
of consecutive samples, with the identity on the other 3 (the blocks of the rotation check,
``estimators.alignment``), on the held-back field scatter std|b| / mean|b|: every axis's offset and scale shows in
it wherever the field points along that axis. Only where the readings are in physical units with a plausible
|field|: raw counts are never "already calibrated".
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..core.arrays import row_norms
from ..estimators.base import FitResult
from ..core.limits import EARTH_FIELD_UT
from ..data.recording import Recording
from .judge import field_ut

#: the fit must lower the held-back field scatter below the identity's by more than this share to be handed out; a
#: tie keeps the input (no change is the safer answer: the fit's parameters have to earn their place)
IDENTITY_MIN_GAIN = 0.0
#: samples the check uses at most (evenly spaced in time): the refit is one more fit of the chosen model
IDENTITY_MAX_SAMPLES = 200_000
#: blocks and held-back blocks (as the rotation check, so the two checks see the same split)
_BLOCKS, _HELD_BACK, _SEED = 10, 3, 0


def _scatter(b: np.ndarray) -> float:
    r = row_norms(b)
    return float(np.std(r) / np.mean(r))


def held_back_rows(n: int) -> np.ndarray:
    """Mask of the held-back samples: 3 of 10 blocks of consecutive samples (real data are correlated in time)."""
    edges = np.linspace(0, n, _BLOCKS + 1).astype(int)
    test = np.zeros(n, dtype=bool)
    for b in np.random.default_rng(_SEED).choice(_BLOCKS, size=_HELD_BACK, replace=False):
        test[edges[b]:edges[b + 1]] = True
    return test


def identity_check(rec: Recording, refit: Callable[[np.ndarray], FitResult],
                   heading_cost: Callable[[np.ndarray, np.ndarray], float] | None = None) -> dict | None:
    """Held-back field scatter (%) of the chosen model refitted on the training blocks (``refit(train_mask)``) and
    of the input unchanged, and whether the input is kept; None where the check does not apply (units not physical
    or |field| implausible).

    ``heading_cost(calibrated_all_rows, test_mask)``: a held-back criterion that ranks heading (the gyro's kinematic
    residual, ``pipeline.kinematic``); where given and finite for both, it decides instead of the field scatter,
    which sees |b| only (issue 20)."""
    f_ut = field_ut(float(np.median(row_norms(rec.mag))), rec.units)
    if f_ut is None or not EARTH_FIELD_UT[0] <= f_ut <= EARTH_FIELD_UT[1] or len(rec) < 2 * _BLOCKS:
        return None
    n = len(rec)
    used = np.zeros(n, dtype=bool)
    used[::max(1, math.ceil(n / IDENTITY_MAX_SAMPLES))] = True   # evenly spaced, as the rotation check
    test = held_back_rows(n)
    fit = refit(~test & used)   # where these are choice.training_rows, auto's choice hands its fit over
    test &= used
    s_fit, s_id = _scatter(fit.calibrated(rec.mag[test])), _scatter(rec.mag[test])
    gain = 1.0 - s_fit / s_id if s_id > 0 else 0.0
    out = {"scatter_fit_pct": 100 * s_fit, "scatter_identity_pct": 100 * s_id, "gain": gain,
           "keep_input": bool(not gain > IDENTITY_MIN_GAIN), "threshold": IDENTITY_MIN_GAIN, "criterion": "field scatter"}
    if heading_cost is not None:
        c_fit, c_id = heading_cost(fit.calibrated(rec.mag), test), heading_cost(np.asarray(rec.mag, float), test)
        if math.isfinite(c_fit) and math.isfinite(c_id) and c_id > 0:
            k_gain = 1.0 - c_fit / c_id
            # the fit is handed out when either held-back criterion prefers it: the kinematic residual ranks the
            # field's directions but is dominated by differentiation noise where the sensor turns fast (broad_35's
            # magnet phase, tuning set: -7 % for a fit that lowered the field scatter by 75 % and the heading RMS
            # from 18.9 to 4.0 deg); the field scatter missed broad_01's fit (tuning: +4 % kinematic, -115 % scatter)
            out.update({"kinematic_fit": c_fit, "kinematic_identity": c_id, "kinematic_gain": k_gain,
                        "keep_input": bool(out["keep_input"] and not k_gain > IDENTITY_MIN_GAIN),
                        "criterion": "field scatter and kinematic"})
    return out


__all__ = ["IDENTITY_MIN_GAIN", "held_back_rows", "identity_check"]
