"""A CSV recording as the neutral ``Log``: the table parsed by ``compasscal.io.csv`` (the one CSV parser), its
columns read by name: time, magnetometer, attitude (qw,qx,qy,qz body FRD -> NED, scalar first, or roll,pitch,yaw in
degrees), position (lat, lon, alt_m), current_a, throttle.

Rows are cleaned as ``calibrate`` cleans its input, each drop counted in a note: a row without a time stamp, an
attitude row whose quaternion is NaN, zero or not of unit length (or whose angles are not finite), a row repeating
the time stamp of the row before. Quaternion columns written x,y,z,w under qw..qz headers (a common mistake) are
recognised by the attitude they imply -- a vehicle lying on its side or upside down for most of the flight -- and
read in that order, with a warning.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.units import normalise_unit
from ..data.recording import require_time_order
from .csv import _decode, _parse_careful, _read_bytes, _read_numeric_fast, _time_seconds, time_column, unit_from_header
from .csv_checks import unreadable_magnetometer_axis
from .csv_lines import row_lines
from .log import Attitude, Log, LogFormat, MagStream, series, sorted_unique

#: a quaternion whose norm is farther than this from 1 is not an attitude (a NaN, zero or damaged row)
MAX_QUATERNION_NORM_ERROR = 0.1
#: columns under qw..qz headers are read as x,y,z,w when that order puts the vehicle within this tilt (median)
#: while the written order does not (a flight is mostly near level)
LEVEL_TILT_DEG = 45.0

_NAMES = {"lat": ("lat", "latdeg", "latitude"), "lon": ("lon", "londeg", "lng", "longitude"),
          "alt": ("altm", "alt", "altitude"), "current": ("currenta", "current"), "throttle": ("throttle",)}


def read_csv_log(path: str | os.PathLike, *, units: str | None = None, flight: bool = False) -> Log:
    """A CSV recording as a Log. ``flight``: an in-flight calibration reads it (time and attitude columns are then
    required, and the magnetometer unit defaults to uT instead of counts)."""
    name = Path(path).name
    raw = _read_bytes(path)
    parsed = _read_numeric_fast(raw, path, None, every_column=True) or _parse_careful(_decode(raw, path), path, None)
    header, selected, keys, column_block = parsed

    def col(*names: str) -> np.ndarray | None:
        for n in names:
            if n in keys:
                return column_block([keys.index(n)])[:, 0]
        return None

    mag = column_block(selected["mag"])
    n = mag.shape[0]
    unreadable_magnetometer_axis(mag, [header[i] for i in selected["mag"]], name)
    t = None
    time_col = time_column(keys)
    if time_col is not None:
        column = column_block([time_col])[:, 0]
        if flight:
            _flight_time_usable(column, header[time_col], name)
        t = _time_seconds(column, header[time_col], path)
        require_time_order(t, name, line_of=row_lines(path))   # as read_recording: refused for every verb
    if t is None and flight:
        raise InputError(f"{name}: missing column(s) t (found: {', '.join(header)}); a flight CSV needs a time "
                         "column in seconds")
    timed = t is not None
    t = t if t is not None else np.arange(n, dtype=np.float64)
    unit = units or unit_from_header(header[selected["mag"][0]]) or ("uT" if flight else "counts")
    notes: list[str] = []
    finite_t = np.isfinite(t)
    if flight and not np.all(finite_t):
        notes.append(f"{name}: {int(np.count_nonzero(~finite_t))} of {n} rows have no time stamp and are dropped")
    ok = finite_t & np.all(np.isfinite(mag), axis=1)
    unread = int(np.count_nonzero(finite_t & ~ok))
    if flight and unread:
        notes.append(f"{name}: {unread} of {n} rows have a magnetometer cell that is empty, NaN or inf and are dropped")
    stream = MagStream(0, t[ok], mag[ok], normalise_unit(unit), False,
                       "CSV " + ",".join(header[i] for i in selected["mag"]))
    attitude = _attitude(col, t, name, notes, flight)
    lat, lon, alt = col(*_NAMES["lat"]), col(*_NAMES["lon"]), col(*_NAMES["alt"])
    position = None
    if lat is not None and lon is not None:
        alt_km = (alt if alt is not None else np.zeros_like(lat)) * 1e-3
        position = series(t, np.column_stack([lat, lon, alt_km]), "CSV lat,lon,alt_m")
    cur, thr = col(*_NAMES["current"]), col(*_NAMES["throttle"])
    for note in notes:
        warnings.warn(note, stacklevel=3)
    return Log(source=str(path), format=LogFormat.CSV, streams=(stream,), attitude=attitude, position=position,
               current_a=None if cur is None else series(t, cur, "CSV current_a"),
               throttle=None if thr is None else series(t, thr, "CSV throttle"), notes=tuple(notes),
               metadata={"time": "column" if timed else "row", "rows": n})


def _flight_time_usable(column: np.ndarray, header: str, name: str) -> None:
    """InputError unless the time column of a flight CSV can order its rows: at least two distinct numbers (the
    attitude is interpolated to each magnetometer row by time). Rows out of time order are refused for every CSV
    (``compasscal.data.recording.require_time_order``): they would pair readings with the wrong attitude."""
    finite = np.isfinite(column)
    values = column[finite]
    if values.size < 2 or not np.ptp(values) > 0:
        what = "one row" if column.size < 2 else ("no number" if values.size == 0 else "one value in every row")
        raise InputError(f"{name}: time column {header!r} has {what}: a flight CSV needs a time stamp per row, in "
                         "seconds, increasing")


def _attitude(col, t: np.ndarray, name: str, notes: list[str], flight: bool) -> Attitude | None:
    """The attitude columns, cleaned (see the module docstring); None when the CSV has none (InputError for a
    flight)."""
    q = [col(c) for c in ("qw", "qx", "qy", "qz")]
    e = [col(c) for c in ("roll", "pitch", "yaw")]
    if all(v is not None for v in q):
        values = np.column_stack(q)
        with np.errstate(invalid="ignore"):
            good = np.abs(np.linalg.norm(values, axis=1) - 1.0) <= MAX_QUATERNION_NORM_ERROR
        what, source = "a NaN, zero or non-unit quaternion", "CSV qw,qx,qy,qz"
    elif all(v is not None for v in e):
        values = np.column_stack(e)
        good = np.all(np.isfinite(values), axis=1)
        what, source = "a roll, pitch or yaw that is not a number", "CSV roll,pitch,yaw (deg)"
    elif flight:
        raise InputError(f"{name}: no attitude columns: give qw,qx,qy,qz (body FRD -> NED, scalar first) or "
                         "roll,pitch,yaw (deg)")
    else:
        return None
    good &= np.isfinite(t)
    bad = int(np.count_nonzero(np.isfinite(t) & ~good))
    t_ok, v_ok = sorted_unique(t[good], values[good])
    repeated = int(np.count_nonzero(good)) - t_ok.size
    if bad or repeated:
        parts = ([f"{bad} with {what}"] if bad else []) + ([f"{repeated} repeating a time stamp"] if repeated else [])
        notes.append(f"{name}: {bad + repeated} attitude rows dropped ({', '.join(parts)})")
    if t_ok.size < 2:
        if not flight:
            return None
        raise InputError(f"{name}: fewer than two usable attitude rows ({what} or no time stamp in the others)")
    from ..geometry.quaternions import QuaternionRotations as Rotation  # scipy's API, without scipy.spatial's start-up

    if source.startswith("CSV q"):
        if _scalar_last(v_ok):
            notes.append(f"{name}: the qw,qx,qy,qz columns hold the quaternion in x,y,z,w order (as written they "
                         "put the vehicle on its side or upside down); read as x,y,z,w -- write qw,qx,qy,qz "
                         "scalar first to silence this")
            v_ok = v_ok[:, [3, 0, 1, 2]]
            source += " (read as x,y,z,w)"
        return Attitude(t_ok, Rotation.from_quat(v_ok, scalar_first=True), source)
    return Attitude(t_ok, Rotation.from_euler("ZYX", v_ok[:, ::-1], degrees=True), source)


def _median_tilt_deg(q_wxyz: np.ndarray) -> float:
    """The median angle between the body's z axis and down: R[2, 2] of each (normalised) quaternion, from the
    quaternion directly (building two scipy Rotations of every row cost 0.08 s on a 1-hour flight, issue 23)."""
    w, x, y, z = np.asarray(q_wxyz, dtype=np.float64).T
    return _median_arccos_deg((w * w - x * x - y * y + z * z) / (w * w + x * x + y * y + z * z))


def _median_arccos_deg(down: np.ndarray) -> float:
    """``np.degrees(np.median(np.arccos(np.clip(down, -1, 1))))``, the arccos taken of the one or two middle values
    only: it is decreasing, so the middle of the angles is the arccos of the middle of ``down`` (the same figure,
    the two middle angles averaged in the same order)."""
    n = down.size
    middle = np.partition(down, [(n - 1) // 2, n // 2])[[(n - 1) // 2, n // 2]] if n else down
    angles = np.sort(np.arccos(np.clip(middle[::-1], -1.0, 1.0)))
    return float(np.degrees(np.median(angles)))


def _scalar_last(q: np.ndarray) -> bool:
    """True when the columns read as x,y,z,w put the vehicle near level and read as written do not (both orders from
    the same squares, summed in each order's own sequence)."""
    w, x, y, z = np.asarray(q, dtype=np.float64).T
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    as_written = _median_arccos_deg((ww - xx - yy + zz) / (ww + xx + yy + zz))
    swapped = _median_arccos_deg((zz - ww - xx + yy) / (zz + ww + xx + yy))   # read as x,y,z,w: w is the last
    return as_written > LEVEL_TILT_DEG and swapped <= LEVEL_TILT_DEG
