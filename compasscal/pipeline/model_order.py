"""Which models a calibration run fits, richest first, and auto's choice among the usable ones before the held-back
criterion (``pipeline.choice``) has its say: full-accel where it is usable, else the lowest field-strength BIC.

``pipeline.run`` asks here in every place it orders or chooses (the first pass, the lag-compensated refit and the
fall-back after a late refusal), so that the order and the by-BIC choice are the same wherever they are made.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ..core.errors import FitRefused
from ..data.recording import Recording
from .judge import MIN_STATIC_SAMPLES, Verdict

#: the magnetometer-only models auto tries, richest first (full-accel goes before them where gravity enters)
MAG_ONLY_ORDER = ("full", "axis", "sphere")


def auto_order(has_gravity: bool) -> list[str]:
    """The models auto tries, richest first: full-accel where gravity enters the fits, then MAG_ONLY_ORDER."""
    return (["full-accel"] if has_gravity else []) + list(MAG_ONLY_ORDER)


def model_order(model: str, rec: Recording, static: np.ndarray, use_accel: bool, where: str) -> tuple[list[str], bool]:
    """Models to try, richest first, and whether gravity enters on ``static`` (the rows the fits use); or FitRefused
    (a full-accel asked for by name that the data cannot support, the reason naming ``where`` those rows are)."""
    has_gravity = use_accel and rec.has_accel and int(static.sum()) >= MIN_STATIC_SAMPLES
    if model == "full-accel" and not has_gravity:
        if not rec.has_accel:
            raise FitRefused("model full-accel needs an accelerometer; the recording has none: use --model full")
        if not use_accel:
            raise FitRefused("model full-accel needs the accelerometer, which --no-accel switched off")
        raise FitRefused(f"model full-accel needs at least {MIN_STATIC_SAMPLES} quasi-static accelerometer samples, "
                         f"{where} has {int(static.sum())}: hold the sensor still in each orientation for a "
                         "moment, or use a magnetometer-only --model")
    if model == "auto":
        return auto_order(has_gravity), has_gravity
    return [model], has_gravity


def reference_models(model: str, has_gravity: bool) -> list[str]:
    """The richer models auto would fit beside a simpler one asked for by name, richest first (minmax, outside
    auto: the full model, what it leaves out is measured against)."""
    if model == "minmax":
        return ["full"]
    auto = auto_order(has_gravity)
    return auto[:auto.index(model)] if model in ("sphere", "axis") else []


def bics(names: Sequence[str], verdicts: Mapping[str, Verdict]) -> dict[str, float]:
    """The field-strength BIC of each of ``names`` as judged (``judge.bic``)."""
    return {n: verdicts[n].quality["bic"] for n in names}


def by_bic(usable: Sequence[str], verdicts: Mapping[str, Verdict]) -> str:
    """auto's choice among ``usable`` (not empty) before the held-back criterion: full-accel where it is usable
    (its rotation held up), else the lowest BIC (the first of ``usable`` on a tie)."""
    if "full-accel" in usable:
        return "full-accel"
    bic = bics(usable, verdicts)
    return min(usable, key=lambda n: bic[n])
