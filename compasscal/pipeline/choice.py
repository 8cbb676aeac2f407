"""auto's choice among the models the data support (sphere / axis / full / full-accel) and, with the identity check
(``pipeline.identity``), against the input as logged: one held-back criterion that ranks heading.

Where the gyro makes it observable: each usable model refitted on 7 of 10 blocks of consecutive samples (the
identity check's blocks), then on the other 3 the field directions of samples ``kinematic.PAIR_INTERVAL_S`` apart,
carried into one frame by the gyro, must agree (``kinematic.pair_cost``, degrees). Each candidate is scored as auto
would hand it out: a sensor-frame fit with the gyro-measured rotation of its training rows where that is
significant, full-accel with its own magnetometer-to-accelerometer rotation, the input as it stands. Without a gyro
(or where the criterion cannot be evaluated) the choice is as before issue 20: full-accel where its rotation holds
up, else the field-strength BIC.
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

#: auto chooses on the held-back criterion (False: full-accel first, then BIC, as before issue 20)
HELD_BACK_CHOICE = True
#: samples each model is refitted on at most (evenly spaced): on 1e6 rows the identity check's 200,000 made auto
#: 27-37 % slower (three fits instead of one; measured under load)
CHOICE_MAX_SAMPLES = 50_000
#: a richer model must lower the held-back criterion by more than this share to be chosen over the simplest usable
#: one. Set on the tuning set (benchmarks/real/manifest.toml): broad_31's axis fit scored 0.4 % below its sphere
#: while the sphere's heading is 0.1-0.15 deg better; broad_35's magnet phase full 6-7.5 % below sphere and axis
#: with the better heading (5.93 vs 6.07 deg); broad_03's full 17 % below the sphere. broad_09's sphere, 3.8 % below
#: its full fit, is 0.4 deg better with the lag removed (3.65 vs 4.04) and 0.18 worse as applied without it (10.00
#: vs 9.82, of which ~6 deg is the unexported 12 ms lag): the criterion sees time-aligned data (``run``: the refit)
CHOICE_MIN_GAIN = 0.02


@dataclass
class Choice:
    """The model chosen, the figures for quality, and the fits on the training rows (which the identity check,
    refitting the chosen model on the same rows, reuses rather than fitting again)."""

    chosen: str
    figures: dict
    train: np.ndarray | None = None
    fits: dict[str, FitResult] = field(default_factory=dict)
    frame: kinematic.GyroFrame | None = None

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


def _frame(made: Choice, rec: Recording) -> kinematic.GyroFrame | None:
    if made.frame is None and kinematic.usable(rec):
        made.frame = kinematic.gyro_frame(rec, held_back_rows(len(rec)))
    return made.frame


def held_back_cost(made: Choice, rec: Recording, fit: FitResult | None) -> float:
    """The held-back criterion (deg) of a fit on the training rows (None: the input as logged), as auto would hand
    it out; NaN where the gyro cannot evaluate it."""
    frame = _frame(made, rec)
    if frame is None:
        return float("nan")
    if fit is None:
        return kinematic.pair_cost(frame, rec.mag[frame.rows])
    b_test = fit.calibrated(rec.mag[frame.rows])
    if fit.frame == "sensor":
        train = ~held_back_rows(len(rec)) if made.train is None else made.train
        R = kinematic.training_rotation(rec, fit.calibrated, train)
        if R is not None:
            b_test = b_test @ R   # b_body = R^T b, row-wise (kinematic.rotated_fit)
    return kinematic.pair_cost(frame, b_test)


def heading_cost(made: Choice, rec: Recording) -> Callable[[FitResult | None], float] | None:
    """The criterion for the identity check, or None where there is no gyro to evaluate it."""
    if not (HELD_BACK_CHOICE and kinematic.usable(rec)):
        return None
    return lambda fit: held_back_cost(made, rec, fit)


def by_heading(rec: Recording, names: list[str], bic: dict[str, float],
               refit: Callable[[str, np.ndarray], FitResult], default: str) -> Choice:
    """The choice among ``names`` (usable models); ``default`` where the criterion cannot decide. ``refit(name,
    rows)`` fits a model on the rows given (without a fixed field strength: the criterion sees directions only)."""
    if len(names) == 1:
        return Choice(names[0], {"criterion": "the only model supported", "chosen": names[0]})
    by_bic = min(names, key=lambda n: bic[n])
    if not kinematic.usable(rec):
        return Choice(default, {"criterion": "full-accel first, then BIC", "chosen": default, "by_bic": by_bic})
    train, _ = training_rows(len(rec))
    made = Choice(default, {}, train)
    made.fits = {name: refit(name, train) for name in names}
    costs = {name: held_back_cost(made, rec, fit) for name, fit in made.fits.items()}
    if not all(math.isfinite(c) and c > 0 for c in costs.values()):
        made.figures = {"criterion": "full-accel first, then BIC", "chosen": default, "by_bic": by_bic,
                        "heading_cost_deg": costs,
                        "why": "the held-back heading criterion could not be evaluated for every model"}
        return made
    simplest = min(names, key=lambda n: _PARAMS[n])
    best = min(names, key=lambda n: (costs[n], _PARAMS[n]))
    if not 1.0 - costs[best] / costs[simplest] > CHOICE_MIN_GAIN:
        best = simplest
    made.chosen = best
    made.figures = {"criterion": "held-back heading", "chosen": best, "by_bic": by_bic, "default": default,
                    "heading_cost_deg": costs, "pair_interval_s": kinematic.PAIR_INTERVAL_S}
    return made


#: parameters of each model (the order of simplicity)
_PARAMS = {"minmax": 6, "sphere": 4, "axis": 7, "full": 10, "full-accel": 13}


def note(figures: dict) -> str | None:
    """Why auto chose its model where the held-back criterion overruled the choice without it."""
    if figures.get("criterion") != "held-back heading" or figures["chosen"] == figures["default"]:
        return None
    costs = ", ".join(f"{n} {c:.3g}" for n, c in figures["heading_cost_deg"].items())
    return (f"auto: the {figures['chosen']} model was chosen over {figures['default']} because its field directions "
            f"agree better with the gyro on held-back samples (RMS angle between readings "
            f"{figures['pair_interval_s']:g} s apart, deg: {costs}), which ranks heading where BIC sees only the "
            "field strength")


__all__ = ["HELD_BACK_CHOICE", "CHOICE_MAX_SAMPLES", "CHOICE_MIN_GAIN", "Choice", "training_rows", "held_back_cost",
           "heading_cost", "by_heading", "note"]
