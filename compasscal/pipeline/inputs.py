"""Checks of run_calibration's arguments and of the readings' size, before anything is fitted."""

from __future__ import annotations

import math

from ..core.errors import InputError
from ..core.limits import EARTH_FIELD_UT, READING_MAGNITUDE_RANGE
from ..data.recording import Recording, require_plausible_magnitude
from .judge import field_ut


def check_field_strength(value: float, units: str) -> None:
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"--field-strength must be a positive number in the recording's units, not {value}")
    value_ut = field_ut(value, units)
    if value_ut is not None and not EARTH_FIELD_UT[0] <= value_ut <= EARTH_FIELD_UT[1]:
        shown = f"{value:g} {units}" if units == "uT" else f"{value:g} {units} is {value_ut:.4g} uT,"
        raise InputError(f"--field-strength {shown} outside Earth's "
                         f"{EARTH_FIELD_UT[0]:g}-{EARTH_FIELD_UT[1]:g} uT: check the value and --units")


def check_magnitude(recording: Recording) -> None:
    """A unit problem, not a geometry one (``data.recording.require_plausible_magnitude``, which flight uses too)."""
    require_plausible_magnitude(recording.mag, recording.units)


__all__ = ["READING_MAGNITUDE_RANGE", "check_field_strength", "check_magnitude"]
