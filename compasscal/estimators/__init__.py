"""Estimators, one module each, sharing one interface (see ``base``).

``minmax``: the paper's eq. (7); ``sphere``: offset + radius; ``axis``: the paper's eq. (6), offset + three scale
factors; ``full``: offset + symmetric W (algebraic start, maximum-likelihood refinement); ``full-accel``: offset +
full 3x3 W including the magnetometer-to-accelerometer rotation, from the constant angle between gravity and field.
``auto`` is not an estimator but a choice made by ``compasscal.pipeline``.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from ..data.calibration import Model
from ..core.errors import InputError

#: model name -> module name, from the simplest to the richest
MODULES = {Model.MINMAX: "minmax", Model.SPHERE: "sphere", Model.AXIS: "axis", Model.FULL: "full",
           Model.FULL_ACCEL: "full_accel"}
MODEL_NAMES: tuple[Model, ...] = tuple(MODULES)


def get(name: str) -> ModuleType:
    """The estimator module for a model name."""
    if name not in MODULES:
        raise InputError(f"unknown model {name!r}; use one of: auto, {', '.join(MODEL_NAMES)}")
    return importlib.import_module(f"{__name__}.{MODULES[Model(name)]}")
