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
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..data.recording import Recording
from ..estimators.base import FitResult
from . import kinematic
from .identity import held_back_rows

#: auto chooses among sphere / axis / full on the held-back criterion (False: BIC, as before issue 20)
HELD_BACK_CHOICE = True
#: samples each model is refitted on at most (evenly spaced): on 1e6 rows the identity check's 200,000 made auto
#: 27-37 % slower (three fits instead of one; measured under load); the kinematic residual itself reads at most
#: estimators.timing.LAG_MAX_POINTS instants
CHOICE_MAX_SAMPLES = 50_000
#: a richer model must lower the held-back kinematic cost by more than this share to be chosen over the simplest
#: usable one (ties keep fewer parameters, as BIC would)
CHOICE_MIN_GAIN = 0.0


@dataclass
class Choice:
    """The model chosen, the figures for quality, and the fits on the training rows (which the identity check,
    refitting the chosen model on the same rows, reuses rather than fitting again)."""

    chosen: str
    figures: dict
    train: np.ndarray | None = None
    fits: dict[str, FitResult] = field(default_factory=dict)

    def refit(self, name: str, rows: np.ndarray, fit: Callable[[np.ndarray], FitResult]) -> FitResult:
        """The training fit of ``name`` where ``rows`` are the training rows, else ``fit(rows)``."""
        if name in self.fits and self.train is not None and np.array_equal(rows, self.train):
            return self.fits[name]
        return fit(rows)


def training_rows(n: int, max_samples: int = CHOICE_MAX_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """(training rows, held-back rows): evenly spaced, at most ``max_samples``, the held-back blocks of
    ``identity.held_back_rows`` (the identity check's rows where n <= CHOICE_MAX_SAMPLES, so it reuses the fit)."""
    used = np.zeros(n, dtype=bool)
    used[::max(1, math.ceil(n / max_samples))] = True
    test = held_back_rows(n)
    return ~test & used, test & used


def by_heading(rec: Recording, names: list[str], bic: dict[str, float],
               refit: Callable[[str, np.ndarray], FitResult]) -> Choice:
    """The choice among ``names`` (usable, magnetometer-only). ``refit(name, rows)`` fits a model on the rows
    given (without a fixed field strength: the criterion sees directions only)."""
    if len(names) == 1:
        return Choice(names[0], {"criterion": "the only model supported", "chosen": names[0]})
    by_bic = min(names, key=lambda n: bic[n])
    if not kinematic.usable(rec):
        return Choice(by_bic, {"criterion": "BIC", "chosen": by_bic})
    train, test = training_rows(len(rec))
    fits = {name: refit(name, train) for name in names}
    costs = {name: kinematic.held_back_cost(rec, fit.calibrated(rec.mag), test) for name, fit in fits.items()}
    if not all(math.isfinite(c) and c > 0 for c in costs.values()):
        return Choice(by_bic, {"criterion": "BIC", "chosen": by_bic, "kinematic_cost": costs,
                               "why": "the held-back kinematic cost could not be evaluated for every model"},
                      train, fits)
    simplest = min(names, key=lambda n: _PARAMS[n])
    best = min(names, key=lambda n: (costs[n], _PARAMS[n]))
    if not 1.0 - costs[best] / costs[simplest] > CHOICE_MIN_GAIN:
        best = simplest
    return Choice(best, {"criterion": "held-back kinematic", "chosen": best, "by_bic": by_bic,
                         "kinematic_cost": costs}, train, fits)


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


__all__ = ["HELD_BACK_CHOICE", "CHOICE_MAX_SAMPLES", "CHOICE_MIN_GAIN", "Choice", "training_rows", "by_heading", "note"]
