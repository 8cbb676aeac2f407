"""Magnetic field units. Inside compasscal every array is float64 in the unit named beside it."""

from __future__ import annotations

import math

from .errors import InputError
from .limits import EARTH_FIELD_WMM_UT

#: Magnetic units a recording or calibration may be in, with their size in microtesla (None: raw counts).
FIELD_UNITS_UT: dict[str, float | None] = {
    "uT": 1.0,
    "nT": 1e-3,
    "T": 1e6,
    "gauss": 100.0,
    "mgauss": 0.1,
    "counts": None,
}

_ALIASES = {
    "ut": "uT", "microtesla": "uT", "µt": "uT",
    "nt": "nT", "nanotesla": "nT",
    "t": "T", "tesla": "T",
    "g": "gauss", "gauss": "gauss", "ga": "gauss",
    "mg": "mgauss", "mgauss": "mgauss", "milligauss": "mgauss", "mga": "mgauss",
    "counts": "counts", "count": "counts", "lsb": "counts", "raw": "counts",
}


def normalise_unit(unit: str) -> str:
    """Return the canonical name of a field unit, or raise InputError naming the accepted ones."""
    key = str(unit).strip()
    if key in FIELD_UNITS_UT:
        return key
    canon = _ALIASES.get(key.lower())
    if canon is None:
        raise InputError(f"unknown field unit {unit!r}; use one of: {', '.join(FIELD_UNITS_UT)}")
    return canon


def unit_to_ut(unit: str) -> float | None:
    """Size of one ``unit`` in microtesla, None for raw counts."""
    return FIELD_UNITS_UT[normalise_unit(unit)]


def physical_unit_ut(unit: str) -> float:
    """Size of one ``unit`` in microtesla; InputError for raw counts, which have none without a scale."""
    size = unit_to_ut(unit)
    if size is None:
        raise InputError(f"{unit} has no size in uT: raw counts need a counts-per-unit scale")
    return size


def format_field_ut(value_ut: float) -> str:
    """A field size for a message: ``52.3 uT``; under 0.1 uT in nT (0.00048 uT is ``0.48 nT``, not ``0.0 uT``)."""
    if abs(value_ut) >= 0.1 or value_ut == 0 or not math.isfinite(value_ut):
        return f"{value_ut:.1f} uT"
    return f"{value_ut * 1e3:.3g} nT"


def convert_field(values, from_unit: str, to_unit: str):
    """Convert field values between physical units; raw counts cannot be converted without a scale."""
    a, b = unit_to_ut(from_unit), unit_to_ut(to_unit)
    if a is None or b is None:
        if normalise_unit(from_unit) == normalise_unit(to_unit):
            return values
        counts, other = (from_unit, to_unit) if a is None else (to_unit, from_unit)
        raise InputError(f"cannot convert {from_unit} to {to_unit}: {counts} (raw counts) have no size in uT "
                         f"without a counts-per-unit scale; give the readings' own unit (--units {other} if "
                         f"they are in {other})")
    return values * (a / b)


#: counts per uT of common magnetometers at their usual range (datasheets), to name when raw counts are likely
COUNTS_PER_UT = {
    "HMC5883L at +-1.3 G (1090 LSB/G)": 10.9,
    "LSM303DLHC / LSM9DS1 at +-4 G": 11.0,
    "QMC5883L at +-2 G (12000 LSB/G)": 120.0,
    "QMC5883L at +-8 G (3000 LSB/G)": 30.0,
    "LIS3MDL at +-4 G (6842 LSB/G)": 68.42,
    "AK8963 16-bit (MPU-9250, 0.15 uT/LSB)": 1.0 / 0.15,
    "AK8963 14-bit (0.6 uT/LSB)": 1.0 / 0.6,
    "BMM150 (16 LSB/uT)": 16.0,
    "MotionCal Raw: lines (10 per uT)": 10.0,
}


def likely_units(field_size: float, units: str) -> list[tuple[str, float]]:
    """Units in which ``field_size`` (a fitted field strength, e.g. the sphere radius, as a number in ``units``)
    lies in Earth's range ``limits.EARTH_FIELD_WMM_UT``: (unit, or "counts (sensor)", the field in uT), the one
    nearest the range's (geometric) middle first; the given unit is left out. Use the *fitted* field, never |raw|:
    a large hard iron dominates the raw magnitude but not the radius."""
    given = normalise_unit(units)
    if not 0 < field_size < math.inf:
        return []
    lo, hi = EARTH_FIELD_WMM_UT
    found = [(name, field_size * size) for name, size in FIELD_UNITS_UT.items()
             if size is not None and name != given and lo <= field_size * size <= hi]
    if given != "counts":
        found += [(f"counts ({sensor})", field_size / per_ut) for sensor, per_ut in COUNTS_PER_UT.items()
                  if lo <= field_size / per_ut <= hi]
    middle = math.sqrt(lo * hi)
    # a physical unit first (it needs no sensor to be assumed), then the nearest to the middle of the range
    return sorted(found, key=lambda item: (item[0].startswith("counts"), abs(math.log(item[1] / middle))))


def units_hint(field_size: float, units: str) -> str:
    """A clause for a message naming the likeliest unit of ``field_size`` and the option, '' when none fits."""
    options = likely_units(field_size, units)
    if not options:
        return ""
    unit, ut = options[0]
    option = "counts" if unit.startswith("counts") else unit
    also = [u for u, _ in options[1:] if u.startswith("counts")][:1]
    return (f"; the fitted field {field_size:.4g} {units} would be {ut:.3g} uT in {unit}, within Earth's "
            f"{EARTH_FIELD_WMM_UT[0]:g}-{EARTH_FIELD_WMM_UT[1]:g} uT: likely --units {option}"
            + (f" (or raw {also[0]})" if also and option != "counts" else ""))


STANDARD_GRAVITY_MPS2 = 9.80665
