"""Checks of a CSV recording's columns that turn a silently wrong reading into a one-line error or a warning that
names the column and the fix: --columns naming one column twice or the time as an axis, a magnetometer column with
no number, two columns of one name, and the likely cause of a cell that is not a number."""

from __future__ import annotations

import re

import numpy as np

from ..core.errors import InputError

_DECIMAL_COMMA = re.compile(r"^[+-]?\d+,\d+(?:[eE][+-]?\d+)?$")


def refuse_reused_columns(names: list[str], time_header: str | None) -> None:
    """--columns that name one column twice, or the time column as an axis: each axis would read another axis's
    values (or the time), a silently wrong recording."""
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InputError(f"--columns names {', '.join(repr(n) for n in twice)} more than once: each axis needs "
                         "its own column (mx,my,mz[,ax,ay,az[,gx,gy,gz]])")
    if time_header is not None and time_header in names:
        raise InputError(f"--columns names {time_header!r}, the time column, as a sensor axis: give the "
                         "magnetometer's (and accelerometer's, gyro's) columns")


def refuse_other_quantity(header: list[str], groups: dict[str, list[int] | None],
                          found: dict[str, list[int] | None]) -> None:
    """--columns whose magnetometer (accelerometer, gyro) names are the columns the header names another quantity's
    (``--columns ax,ay,az`` in a file with mx,my,mz): the accelerometer would be calibrated as a magnetometer, in raw
    counts without a complaint. Refused only where the header also names that group's own columns (a file whose
    magnetometer columns are misnamed is what --columns is for), and only by names that are no other quantity's
    (``found`` comes from ``find_columns(strict=True)``): ``--columns fx,fy,fz`` in a file t,mx,my,mz,fx,fy,fz is a
    second magnetometer, not the accelerometer some loggers call fx,fy,fz."""
    words = {"mag": "magnetometer", "accel": "accelerometer", "gyro": "gyro"}
    for group, idx in groups.items():
        own = found.get(group)
        if idx is None or own is None or set(idx) == set(own):
            continue
        other = next((q for q, cols in found.items() if q != group and cols is not None and set(cols) == set(idx)),
                     None)
        if other is not None:
            given, right = ",".join(header[i] for i in idx), ",".join(header[i] for i in own)
            fix = ",".join(header[i] for g, cols in groups.items() if cols is not None for i in (found[g] or cols))
            raise InputError(f"--columns gives the {words[other]}'s columns ({given}) as the {words[group]}'s, whose "
                             f"columns the header names {right}: list them magnetometer, accelerometer, gyro "
                             f"(mx,my,mz[,ax,ay,az[,gx,gy,gz]]): --columns {fix}")


def unreadable_magnetometer_axis(mag: np.ndarray, names: list[str], path) -> None:
    """InputError naming a magnetometer column with no number in any row: it cannot be the magnetometer's (an empty
    column, or --columns naming the wrong one); without this every row is dropped later and the command refuses for
    too few samples, or apply and heading check the magnitude of nothing."""
    if mag.shape[0] == 0:
        return
    for j, name in enumerate(names):
        column = mag[:, j]
        if not np.isfinite(column[:100]).any() and not np.isfinite(column).any():
            raise InputError(f"{path}: magnetometer column {name!r} has no number in any of its {column.size} rows "
                             "(all empty, NaN or inf): name the magnetometer's columns with --columns")


def repeated_names(header: list[str], keys: list[str], selected: dict) -> str | None:
    """A warning when a column found by name shares its name with another column (``mx`` twice, or ``mx_uT`` and
    ``mx_counts``): the first is read, which may be the wrong one."""
    chosen = [i for idx in selected.values() if idx for i in idx]
    same = [(header[i], [header[j] for j, k in enumerate(keys) if k == keys[i] and j != i]) for i in chosen]
    same = [(name, others) for name, others in same if others]
    if not same:
        return None
    name, others = same[0]
    return (f"columns {', '.join(repr(h) for h in [name, *others])} have one name: reading the first "
            f"(column {header.index(name) + 1}); pass --columns to choose")


def not_a_number_hint(row: list[str], cell: str) -> str:
    """What a cell that is not a number most likely is, and the fix ('' when nothing is likely)."""
    if _DECIMAL_COMMA.match(cell.strip()):
        return " (a decimal comma: write the numbers with a '.' decimal point)"
    if not any(_is_number(c) for c in row if c.strip()):
        return (" (a row of units or names under the header? delete it: give the unit in the header, e.g. mx_uT, "
                "or with --units)")
    return ""


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False
