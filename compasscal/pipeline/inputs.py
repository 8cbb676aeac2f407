"""Checks of run_calibration's arguments and of the readings' size, before anything is fitted."""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import InputError
from ..core.limits import EARTH_FIELD_UT
from ..data.recording import Recording
from .judge import field_ut


def check_field_strength(value: float, units: str) -> None:
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"--field-strength must be a positive number in the recording's units, not {value}")
    value_ut = field_ut(value, units)
    if value_ut is not None and not EARTH_FIELD_UT[0] <= value_ut <= EARTH_FIELD_UT[1]:
        shown = f"{value:g} {units}" if units == "uT" else f"{value:g} {units} is {value_ut:.4g} uT,"
        raise InputError(f"--field-strength {shown} outside Earth's "
                         f"{EARTH_FIELD_UT[0]:g}-{EARTH_FIELD_UT[1]:g} uT: check the value and --units")


#: magnitudes of readings the fits can handle in any unit: their 4th powers (moments of the algebraic fits) must stay
#: far inside float64's range (1e-308 .. 1e308); no magnetometer unit in use puts Earth's field outside 1e-30..1e30
#: (tesla: 5e-5, nT: 5e4, raw counts: 1e2-1e4)
READING_MAGNITUDE_RANGE = (1e-30, 1e30)
#: rows the magnitude check reads at most (evenly spaced)
MAGNITUDE_ROWS = 100_000


def check_magnitude(recording: Recording) -> None:
    """A unit problem, not a geometry one: readings whose size no unit explains (1e-300, 1e+200) are refused before
    the fits underflow or overflow."""
    # the largest component, not the norm: squaring 1e-300 underflows to 0; of evenly spaced rows of a long
    # recording (an order of magnitude is checked, the median of 100,000 of them is as good)
    mag = recording.mag[::max(1, math.ceil(len(recording) / MAGNITUDE_ROWS))]
    norm = np.max(np.abs(np.where(np.isfinite(mag), mag, 0.0)), axis=1)
    norm = norm[norm > 0]
    if norm.size == 0:
        return  # all zero or missing: clean() says what is wrong with them
    size = float(np.median(norm))
    lo, hi = READING_MAGNITUDE_RANGE
    if not lo <= size <= hi:
        raise InputError(f"the magnetometer readings have a median magnitude of {size:.3g} {recording.units}: no "
                         f"unit puts Earth's field there (outside {lo:g}-{hi:g}); this is a unit or scaling problem in "
                         "the input: rescale the columns to uT, gauss or raw counts and give --units")


__all__ = ["READING_MAGNITUDE_RANGE", "check_field_strength", "check_magnitude"]
