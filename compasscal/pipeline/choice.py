"""auto's choice among the magnetometer-only models that the data support (sphere / axis / full).

Where the gyro makes it observable, on a held-back criterion that ranks heading: each usable model refitted on 7
of 10 blocks of consecutive samples (the identity check's blocks), scored on the other 3 by the gyro's kinematic
residual d u/dt + omega x u (``pipeline.kinematic.held_back_cost``: field directions, each with its own
mounting rotation and gyro bias from the training blocks). The field-strength BIC, which sees |b| only, decides
where there is no gyro or the criterion cannot be evaluated. full-accel, where usable, is chosen before this
(its rotation is validated on held-back samples of its own, ``pipeline.rotation``).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..data.recording import Recording
from ..estimators.base import FitResult
from . import kinematic
from .identity import IDENTITY_MAX_SAMPLES, held_back_rows

#: auto chooses among sphere / axis / full on the held-back criterion (False: BIC, as before issue 20)
HELD_BACK_CHOICE = True
#: a richer model must lower the held-back kinematic cost by more than this share to be chosen over the simplest
#: usable one (ties keep fewer parameters, as BIC would)
CHOICE_MIN_GAIN = 0.0


def by_heading(rec: Recording, names: list[str], bic: dict[str, float],
               refit: Callable[[str, np.ndarray], FitResult]) -> tuple[str, dict]:
    """(chosen model, figures for quality) among ``names`` (usable, magnetometer-only). ``refit(name, rows)``
    fits a model on the rows given."""
    if len(names) == 1:
        return names[0], {"criterion": "the only model supported", "chosen": names[0]}
    by_bic = min(names, key=lambda n: bic[n])
    if not kinematic.usable(rec):
        return by_bic, {"criterion": "BIC", "chosen": by_bic}
    n = len(rec)
    used = np.zeros(n, dtype=bool)
    used[::max(1, math.ceil(n / IDENTITY_MAX_SAMPLES))] = True   # evenly spaced, as the identity check
    test = held_back_rows(n)
    costs = {}
    for name in names:
        fit = refit(name, ~test & used)
        costs[name] = kinematic.held_back_cost(rec, fit.calibrated(rec.mag), test & used)
    if not all(math.isfinite(c) and c > 0 for c in costs.values()):
        return by_bic, {"criterion": "BIC", "chosen": by_bic, "kinematic_cost": costs,
                        "why": "the held-back kinematic cost could not be evaluated for every model"}
    simplest = min(names, key=lambda n: _PARAMS[n])
    best = min(names, key=lambda n: (costs[n], _PARAMS[n]))
    if not 1.0 - costs[best] / costs[simplest] > CHOICE_MIN_GAIN:
        best = simplest
    return best, {"criterion": "held-back kinematic", "chosen": best, "by_bic": by_bic, "kinematic_cost": costs}


#: parameters of each model (the order of simplicity)
_PARAMS = {"minmax": 6, "sphere": 4, "axis": 7, "full": 10, "full-accel": 13}


def note(figures: dict) -> str | None:
    """Why auto chose its model where the held-back criterion overruled BIC."""
    if figures.get("criterion") != "held-back kinematic" or figures["chosen"] == figures["by_bic"]:
        return None
    costs = ", ".join(f"{n} {c:.3g}" for n, c in figures["kinematic_cost"].items())
    return (f"auto: the {figures['chosen']} model was chosen over {figures['by_bic']} (lowest BIC) because it "
            f"follows the gyro better on held-back samples (kinematic residual, (rad/s)^2: {costs}), which ranks "
            "heading where BIC sees only the field strength")


__all__ = ["HELD_BACK_CHOICE", "CHOICE_MIN_GAIN", "by_heading", "note"]
