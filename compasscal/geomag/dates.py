"""Dates as decimal years, the time axis of the field models."""

from __future__ import annotations

import datetime as _dt
import re
from typing import Any

import numpy as np

from ..core.errors import InputError


def _datetime64_to_decimal_year(values: np.ndarray) -> np.ndarray:
    """Year plus the elapsed fraction of that year: ``year + (day_of_year - 1 + time_of_day) / days_in_year``."""
    instants = values.astype("datetime64[us]")
    year_start = instants.astype("datetime64[Y]")
    start_us = year_start.astype("datetime64[us]")
    length_us = (year_start + 1).astype("datetime64[us]") - start_us
    year = year_start.astype(np.int64) + 1970
    return year + (instants - start_us) / length_us


#: dates as text: ISO 8601 extended (2026-05-01, optionally with a time) or basic (20260501), or a decimal year
_ISO_EXTENDED = re.compile(r"^\d{4}-\d{2}(-\d{2}([T ]\d{2}:\d{2}(:\d{2}(\.\d+)?)?)?)?$")
_ISO_BASIC = re.compile(r"^(\d{4})(\d{2})(\d{2})$")
_DECIMAL_YEAR = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)$")
#: decimal years given as text outside this are a mistyped date (the field models cover 1900-2030)
TEXT_YEAR_RANGE = (1000.0, 3000.0)


def _parse_string(text: str) -> np.datetime64 | float:
    """An ISO date/time, or a decimal year written as text ("2026.5"); anything else is an InputError.

    numpy alone would read "20260501" as the year 20,260,501 (and overflow); it is ISO 8601's basic form of
    2026-05-01 and is read as that."""
    stripped = text.strip()
    basic = _ISO_BASIC.match(stripped)
    if basic:
        stripped = "-".join(basic.groups())
    if _ISO_EXTENDED.match(stripped):
        try:
            return np.datetime64(stripped.replace(" ", "T"), "us")
        except ValueError:
            raise InputError(f"date {text!r} is not a calendar date (month 1-12, day within the month)") from None
    if _DECIMAL_YEAR.match(stripped):
        value = float(stripped)
        if TEXT_YEAR_RANGE[0] <= value <= TEXT_YEAR_RANGE[1]:
            return value
        raise InputError(f"date {text!r}: a decimal year must lie in {TEXT_YEAR_RANGE[0]:g}-{TEXT_YEAR_RANGE[1]:g}; "
                         "write a date as YYYY-MM-DD")
    raise InputError(f"date {text!r} is not an ISO date (YYYY-MM-DD) or a decimal year")


def decimal_year(date: Any) -> np.ndarray | float:
    """Convert a date to a decimal year, the WMM convention ``year + (day_of_year - 1) / days_in_year``.

    Accepts a decimal year (float or array, returned as float64), ``datetime.date``, ``datetime.datetime``
    (time of day adds to the fraction; aware datetimes are converted to UTC), ``numpy.datetime64`` (scalar or
    array) or an ISO string ``'YYYY-MM-DD'`` (also ``'YYYY-MM-DDTHH:MM[:SS]'``), or a sequence of these.
    A scalar input gives a Python float, an array input an array.
    """
    if isinstance(date, _dt.datetime):
        if date.tzinfo is not None:
            date = date.astimezone(_dt.timezone.utc).replace(tzinfo=None)
        return float(_datetime64_to_decimal_year(np.array(date, dtype="datetime64[us]")))
    if isinstance(date, _dt.date):
        return float(_datetime64_to_decimal_year(np.array(date, dtype="datetime64[D]")))
    if isinstance(date, str):
        parsed = _parse_string(date)
        if isinstance(parsed, float):
            return parsed
        return float(_datetime64_to_decimal_year(np.array(parsed)))
    if isinstance(date, np.datetime64):
        return float(_datetime64_to_decimal_year(np.array(date)))
    array = np.asarray(date)
    if array.dtype.kind == "M":
        return _datetime64_to_decimal_year(array)
    if array.dtype.kind in "biuf":
        return array.astype(float) if array.ndim else float(array)
    if array.dtype.kind in "UO":
        flat = [decimal_year(item) for item in array.ravel().tolist()]
        return np.array(flat, dtype=float).reshape(array.shape)
    raise InputError(f"cannot interpret {date!r} as a date: give a decimal year, datetime, datetime64 or "
                     "'YYYY-MM-DD'")
