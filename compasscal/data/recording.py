"""The internal table of one magnetometer: time, magnetometer, accelerometer, gyro, GPS, reference heading.

Log readers produce it as a projection of the neutral log (``compasscal.io.log.Log.recording``); a CSV recording is
read into it directly (``compasscal.io.csv``)."""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from ..core.errors import InputError
from ..core.limits import READING_MAGNITUDE_RANGE
from ..core.units import normalise_unit


@dataclass(frozen=True)
class GpsFix:
    """Where and when a recording was made (heights above the WGS84 ellipsoid)."""

    lat_deg: float
    lon_deg: float
    alt_km: float
    #: UTC time of the fix as numpy datetime64, or None if the log has position only.
    time: np.datetime64 | None = None

    @property
    def date(self) -> _dt.date | None:
        """UTC date of the fix, or None."""
        if self.time is None:
            return None
        try:
            return self.time.astype("datetime64[D]").astype(_dt.date)
        except (TypeError, ValueError):
            return None


def site_from_gps(lat_deg: float | None, lon_deg: float | None, alt_km: float | None, date: Any,
                  gps: GpsFix | None) -> tuple[float | None, float | None, float, Any, list[str]]:
    """Where and when, for the field model: explicit values first, then the log's GPS fix.

    Returns (lat, lon, alt_km, date, notes); the notes say what came from the log. A missing altitude is 0 km; a
    date that neither the caller nor the log gives stays None (the caller decides what "today" means for it)."""
    notes: list[str] = []
    if gps is not None and (lat_deg is None or lon_deg is None):
        lat_deg = gps.lat_deg if lat_deg is None else lat_deg
        lon_deg = gps.lon_deg if lon_deg is None else lon_deg
        notes.append(f"location from the log's GPS fix: {lat_deg:.5f}, {lon_deg:.5f}")
        if alt_km is None and gps.alt_km is not None:
            alt_km = gps.alt_km
    if date is None and gps is not None and gps.date is not None:
        date = gps.date
        notes.append(f"date from the log's GPS time: {date.isoformat()}")
    return lat_deg, lon_deg, float(alt_km) if alt_km is not None else 0.0, date, notes


#: rows of a long recording the magnitude check looks at (an order of magnitude is checked: the median of 100,000
#: evenly spaced rows is as good as all of them)
MAGNITUDE_ROWS = 100_000


def require_plausible_magnitude(mag: np.ndarray, units: str) -> None:
    """A unit problem, not a geometry one: readings whose median size no unit explains (1e-300, 1e+200;
    ``core.limits.READING_MAGNITUDE_RANGE``) are refused (InputError) before the fits underflow or overflow. All
    zero or missing readings pass: the cleaning says what is wrong with them."""
    # the largest component, not the norm: squaring 1e-300 underflows to 0
    rows = np.asarray(mag)[::max(1, math.ceil(len(mag) / MAGNITUDE_ROWS))]
    size_per_row = np.max(np.abs(np.where(np.isfinite(rows), rows, 0.0)), axis=1)
    size_per_row = size_per_row[size_per_row > 0]
    if size_per_row.size == 0:
        return
    size = float(np.median(size_per_row))
    lo, hi = READING_MAGNITUDE_RANGE
    if not lo <= size <= hi:
        raise InputError(f"the magnetometer readings have a median magnitude of {size:.3g} {units}: no unit puts "
                         f"Earth's field there (outside {lo:g}-{hi:g}); this is a unit or scaling problem in the "
                         "input: rescale the columns to uT, gauss or raw counts and give --units")


def require_time_order(t_s: np.ndarray | None, name: str, *, first_row: int = 2, before: float | None = None,
                       line_of: Callable[[int], int] | None = None) -> float | None:
    """InputError, in one line naming the first row whose time stamp is below the one before it and the fix, unless
    the finite stamps of ``t_s`` (s) never decrease (NaN stamps are passed over; equal ones are fine). Returns the
    last finite stamp, for the next block of a reader that reads block by block (``before``: the last of the blocks
    read so far; ``first_row``: the file row of ``t_s[0]``, the header being row 1, when no line but the header
    holds no row). ``line_of``: the file's line of a data row (0-based, ``first_row - 2`` being ``t_s[0]``'s), for a
    reader that drops comment and blank lines (``compasscal.io.csv_lines.row_lines``); it is called only to word
    the error.

    Rows out of time order are refused, not sorted: the gyro is integrated between samples (the kinematic criterion
    of the model choice, the heading's tilt and lag), so the file's order is the motion's; a reversed file, a
    logger's late rows and two recordings joined look alike, and sorting the last would interleave two recordings."""
    if t_s is None:
        return before
    t = np.asarray(t_s, dtype=np.float64)
    finite = np.flatnonzero(np.isfinite(t))
    if not finite.size:
        return before
    stamps = t[finite] if before is None else np.concatenate([[before], t[finite]])
    back = np.flatnonzero(stamps[1:] < stamps[:-1])
    if back.size:
        k = int(back[0])
        index = int(finite[k + 1] if before is None else finite[k])   # the index in t_s of stamps[k + 1]
        data_row = first_row - 2 + index
        raise time_order_error(name, data_row + 2 if line_of is None else line_of(data_row), stamps[k],
                               stamps[k + 1])
    return float(stamps[-1])


def time_order_error(name: str, row: int, earlier_s: float, later_s: float) -> InputError:
    """The one-line refusal of a time stamp ``later_s`` below the one before it, ``earlier_s`` (file row ``row``)."""
    return InputError(f"{name}: time goes backwards at row {row} (t {earlier_s:.9g} s, then {later_s:.9g} s): sort "
                      "the rows by time, or split recordings joined into one file")


@dataclass(frozen=True)
class Recording:
    """Samples of one magnetometer, float64, one row per sample.

    ``mag`` is in ``units`` (raw, uncalibrated). ``accel_mps2`` is specific force in m/s^2 (reads about
    (0, 0, -9.81) when level in FRD axes), ``gyro_rad_s`` angular rate in rad/s, ``t_s`` time in seconds.
    Optional arrays are None when the input does not have them.
    """

    mag: np.ndarray
    units: str
    t_s: np.ndarray | None = None
    accel_mps2: np.ndarray | None = None
    gyro_rad_s: np.ndarray | None = None
    gps: GpsFix | None = None
    reference_heading_deg: np.ndarray | None = None
    source: str = ""
    #: rows removed while reading, by reason ("nan", "saturated", "stuck", ...)
    dropped: dict[str, int] = field(default_factory=dict)
    #: anything else a reader found worth keeping (e.g. the autopilot's stored calibration parameters)
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "mag", np.asarray(self.mag, dtype=np.float64).reshape(-1, 3))
        object.__setattr__(self, "units", normalise_unit(self.units))
        n = self.mag.shape[0]
        for name, width in (("t_s", None), ("accel_mps2", 3), ("gyro_rad_s", 3), ("reference_heading_deg", None)):
            value = getattr(self, name)
            if value is None:
                continue
            arr = np.asarray(value, dtype=np.float64)
            arr = arr.reshape(-1, width) if width else arr.reshape(-1)
            if arr.shape[0] != n:
                raise ValueError(f"{name} has {arr.shape[0]} rows, mag has {n}")
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return self.mag.shape[0]

    @property
    def has_accel(self) -> bool:
        return self.accel_mps2 is not None

    @property
    def has_gyro(self) -> bool:
        return self.gyro_rad_s is not None

    def select(self, rows) -> "Recording":
        """A recording with only the given rows (boolean mask or indices)."""
        def take(a):
            return None if a is None else a[rows]
        return replace(self, mag=self.mag[rows], t_s=take(self.t_s), accel_mps2=take(self.accel_mps2),
                       gyro_rad_s=take(self.gyro_rad_s), reference_heading_deg=take(self.reference_heading_deg))

    def with_dropped(self, **counts: int) -> "Recording":
        merged = dict(self.dropped)
        for key, value in counts.items():
            if value:
                merged[key] = merged.get(key, 0) + int(value)
        return replace(self, dropped=merged)
