"""CSV column names: which header cells hold the magnetometer, accelerometer, gyro, time and heading columns (found
by name -- mx,my,mz / mag_x / magX / Mx ... -- or named with ``--columns``), and a unit written into a name.

Split from ``compasscal.io.csv`` (which re-exports every name here) when that module reached its size limit.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

from ..core.errors import InputError
from ..core.units import normalise_unit
from .csv_checks import refuse_other_quantity, refuse_reused_columns, repeated_names

#: candidate header names per quantity, matched after lower-casing and removing '_', '-', ' ', '.', '[..]'
_AXES = "xyz"
_PATTERNS: dict[str, tuple[str, ...]] = {
    "mag": ("m{a}", "mag{a}", "magnetometer{a}", "magfield{a}", "b{a}", "h{a}", "compass{a}", "field{a}"),
    "accel": ("a{a}", "acc{a}", "accel{a}", "accelerometer{a}", "acceleration{a}", "f{a}"),
    "gyro": ("g{a}", "gyr{a}", "gyro{a}", "gyroscope{a}", "w{a}", "omega{a}"),
}
#: names that are a quantity's only by convention of some loggers: "fx,fy,fz" is the specific force (an
#: accelerometer) in some, a filtered or second field in others; the reader takes such columns as that quantity when
#: nothing else is named, but --columns naming them as another quantity is the user's word, not a mistake
_WEAK_PATTERNS = frozenset({"f{a}"})
_TIME = ("t", "time", "timestamp", "times", "ts", "timeus", "timems", "timens", "timestampus", "timestampns")
_HEADING = ("yawdeg", "headingdeg", "refheadingdeg", "referenceheadingdeg", "heading", "yaw")


_UNIT_SUFFIX = re.compile(r"[_\s](ut|nt|gauss|mgauss|mg|ga|counts|lsb|g|mps2|ms2|rads|rad/s|dps|degs|deg/s|s|us|ms)$")


def column_key(name: str) -> str:
    name = re.sub(r"\[.*?\]|\(.*?\)", "", name.strip().lower()).strip()
    name = _UNIT_SUFFIX.sub("", name)
    return re.sub(r"[\s_\-.]", "", name)


def find_columns(keys: list[str], quantity: str, strict: bool = False) -> list[int] | None:
    """The columns the header names ``quantity``'s (first naming pattern that matches), None when none; ``strict``:
    only by names no logger uses for another quantity (not ``_WEAK_PATTERNS``)."""
    for pattern in _PATTERNS[quantity]:
        if strict and pattern in _WEAK_PATTERNS:
            continue
        idx = [keys.index(pattern.format(a=a)) if pattern.format(a=a) in keys else -1 for a in _AXES]
        if all(i >= 0 for i in idx):
            return idx
    return None


def time_column(keys: list[str]) -> int | None:
    """The index of the time column among header ``keys`` (``column_key``'s): the first of ``_TIME`` the header has,
    None without one. The one rule of every reader of a header (files, blocks, text lines arriving live)."""
    name = next((k for k in _TIME if k in keys), None)
    return None if name is None else keys.index(name)


def column_names(columns: str) -> list[str]:
    """--columns' names, InputError unless 3 (mag), 6 (mag, accel) or 9 (mag, accel, gyro): checked per file by the
    reader and once per batch by fleet."""
    names = [c.strip() for c in columns.split(",") if c.strip()]
    if len(names) not in (3, 6, 9):
        raise InputError("--columns takes 3 (mag), 6 (mag, accel) or 9 (mag, accel, gyro) column names, "
                         f"not {len(names)} ({columns})")
    return names


def _select_columns(header: list[str], keys: list[str], columns: str | None, path) -> dict[str, list[int] | None]:
    selected: dict[str, list[int] | None] = {}
    if columns:
        names = column_names(columns)
        missing = [n for n in names if n not in header]
        if missing:
            raise InputError(f"{path}: column(s) {', '.join(missing)} not in header ({', '.join(header)})")
        time_col = time_column(keys)
        refuse_reused_columns(names, None if time_col is None else header[time_col])
        idx = [header.index(n) for n in names]
        selected = {"mag": idx[0:3], "accel": idx[3:6] or None, "gyro": idx[6:9] or None}
        refuse_other_quantity(header, selected, {q: find_columns(keys, q, strict=True) for q in _PATTERNS})
    else:
        for quantity in ("mag", "accel", "gyro"):
            selected[quantity] = find_columns(keys, quantity)
        _say_which(header, keys, selected, path)
        repeated = repeated_names(header, keys, selected)
        if repeated:
            warnings.warn(f"{Path(path).name}: {repeated}", stacklevel=5)
        if selected["mag"] is None:
            raise InputError(f"{path}: no magnetometer columns found in header ({', '.join(header)}); "
                             "name them mx,my,mz or pass --columns")
    return selected


def _say_which(header: list[str], keys: list[str], selected: dict, path) -> None:
    """Two sets of magnetometer columns (``mx_counts`` and ``mag_x``): the first naming pattern wins; say so."""
    if selected.get("mag") is None:
        return
    others = []
    for pattern in _PATTERNS["mag"]:
        idx = [keys.index(pattern.format(a=a)) if pattern.format(a=a) in keys else -1 for a in _AXES]
        if all(i >= 0 for i in idx) and idx != selected["mag"]:
            others.append(",".join(header[i] for i in idx))
    if others:
        used = ",".join(header[i] for i in selected["mag"])
        warnings.warn(f"{Path(path).name}: several magnetometer columns: using {used}, not {'; '.join(others)} "
                      "(pass --columns to choose)", stacklevel=5)


def unit_from_header(name: str) -> str | None:
    """A unit written into the column name ("mx_uT", "mag_x [gauss]"), else None."""
    m = re.search(r"(?:[_\s\[(])(ut|nt|gauss|mgauss|mg|ga|counts|lsb)\]?\)?$", name.strip().lower())
    return normalise_unit(m.group(1)) if m else None
