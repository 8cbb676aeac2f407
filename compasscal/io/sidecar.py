"""The sidecar ``compasscal extract`` writes beside its table, read back with the table.

``extract`` writes a log as the plain 10-column table ``EXTRACT_COLUMNS`` and what is not per-sample -- the
magnetometer unit, the GPS fix, the log's metadata -- to ``<table>.meta.json`` (``cli.extract.sidecar``). A table
read without it would be raw counts with no site: ``calibrate`` fitted it in counts, ``heading`` gave magnetic
heading only. ``with_sidecar`` gives the table the log's unit (where neither --units nor the header names one) and
its GPS fix (where the table has none), and records the sidecar in ``metadata["sidecar"]``. A sidecar that
describes another number of rows than the table holds is not the table's: warned about and not used.
(``data.provenance`` reads the same file for the log's metadata and axis mapping.)
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.units import normalise_unit, unit_to_ut
from ..data.recording import GpsFix, Recording
from .thinning import THINNED

#: the table's header (``compasscal extract``): time, magnetometer, accelerometer (m/s^2), gyro (rad/s)
EXTRACT_COLUMNS = ("t", "mx", "my", "mz", "ax", "ay", "az", "gx", "gy", "gz")
SIDECAR_SUFFIX = ".meta.json"
#: ``Recording.metadata["units_source"]`` of a unit taken from the sidecar
UNITS_FROM_SIDECAR = "sidecar"


def sidecar_path(table: str | os.PathLike) -> Path:
    return Path(f"{os.fspath(table)}{SIDECAR_SUFFIX}")


def read_sidecar(table: str | os.PathLike) -> dict[str, Any] | None:
    """The sidecar of ``table`` as ``extract`` wrote it (a JSON object naming the extract columns), else None."""
    try:
        data = json.loads(sidecar_path(table).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or tuple(data.get("columns") or ()) != EXTRACT_COLUMNS:
        return None
    return data


def _unit(data: dict[str, Any]) -> str | None:
    """The sidecar's physical magnetometer unit; None for counts or anything unreadable (no unit to give)."""
    try:
        unit = normalise_unit(str(data.get("units")))
        return unit if unit_to_ut(unit) is not None else None
    except InputError:
        return None


def _gps(data: dict[str, Any]) -> GpsFix | None:
    fix = data.get("gps")
    if not isinstance(fix, dict):
        return None
    try:
        lat, lon = float(fix["lat_deg"]), float(fix["lon_deg"])
        alt = float(fix.get("alt_km") or 0.0)
        time = np.datetime64(fix["time_utc"]) if fix.get("time_utc") else None
    except (KeyError, TypeError, ValueError):
        return None
    if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90.0 and math.isfinite(alt)):
        return None
    return GpsFix(lat_deg=lat, lon_deg=lon, alt_km=alt, time=time)


def with_sidecar(rec: Recording, table: str | os.PathLike) -> Recording:
    """``rec`` (the CSV ``table`` as read) with its sidecar's unit and GPS fix, as the module explains."""
    data = read_sidecar(table)
    if data is None:
        return rec
    side = sidecar_path(table)
    thinned = rec.metadata.get(THINNED)
    rows = int(thinned["rows"]) if isinstance(thinned, dict) else len(rec)
    if data.get("samples") != rows:
        warnings.warn(f"{Path(table).name}: its sidecar {side.name} describes {data.get('samples')} samples, the table "
                      f"holds {rows}: not this table's, so its unit and GPS fix are not used", stacklevel=3)
        return rec
    metadata = {**rec.metadata, "sidecar": str(side)}
    unit, source = rec.units, rec.metadata.get("units_source")
    found = _unit(data)
    if found is not None and source == "default":
        unit, metadata["units_source"] = found, UNITS_FROM_SIDECAR
    elif found is not None and found != rec.units:
        warnings.warn(f"{Path(table).name}: read in {rec.units} ({'--units' if source == 'option' else 'its header'}); "
                      f"its sidecar {side.name} says the log's magnetometer unit is {found}", stacklevel=3)
    gps = rec.gps if rec.gps is not None else _gps(data)
    return replace(rec, units=unit, gps=gps, metadata=metadata)


__all__ = ["EXTRACT_COLUMNS", "SIDECAR_SUFFIX", "UNITS_FROM_SIDECAR", "read_sidecar", "sidecar_path",
           "with_sidecar"]
