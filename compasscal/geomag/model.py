"""Public entry point: ``field()`` evaluates a geomagnetic model at arrays of points and dates."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..core.errors import FieldModelError
from .coefficients import MODELS, load_model
from .dates import decimal_year
from .synthesis import synthesize

ALT_MIN_KM = -1.0           # WMM validity in height above the WGS84 ellipsoid
ALT_MAX_KM = 850.0
BLACKOUT_H_NT = 2000.0      # WMM report: compass unreliable where H < 2000 nT ("blackout zone") ...
CAUTION_H_NT = 6000.0       # ... and to be used with caution where H < 6000 nT
GRID_LAT_DEG = 55.0         # grid variation is defined poleward of +-55 deg (polar stereographic grids)

# Error model: (declination constant deg, declination coefficient nT, inclination deg).
# D uncertainty = sqrt(c^2 + (k / H)^2). WMM2025: WMM2025 technical report. WMMHR2025: 0.25 deg / 5205 nT and
# I = 0.19 deg as used for the WMMHR2025 error model by pygeomag 1.1.0 (NOAA's own `wmmhr` package lists
# 5199 nT). IGRF-14 publishes no error model: the WMM2025 one is used as an approximation (IGRF and WMM agree
# to ~100 nT around 2025; the uncertainty of IGRF for past epochs is larger and not represented).
_ERROR_MODELS = {"wmm2025": (0.26, 5417.0, 0.20), "wmmhr2025": (0.25, 5205.0, 0.19), "igrf14": (0.26, 5417.0, 0.20)}


#: points per block of the derived elements: their (block,) temporaries stay below glibc's 128 KiB mmap threshold
#: (a fresh mapping per temporary costs its page faults) and in cache
_BLOCK = 8192


class FieldModelWarning(UserWarning):
    """The field model was asked for a date outside its validity window and extrapolated."""


@dataclass(frozen=True)
class GeomagResult:
    """Field elements at each point, arrays of the broadcast input shape (0-d arrays for scalar input).

    Components are in the geodetic frame at the point: north (X), east (Y), down (Z), in nT; angles in degrees,
    declination positive east of true north, inclination positive down. Rates are per year. The grid variation
    (declination relative to grid north of a polar stereographic grid) is NaN between 55S and 55N.
    """

    model: str
    north_nT: np.ndarray
    east_nT: np.ndarray
    down_nT: np.ndarray
    horizontal_nT: np.ndarray
    total_nT: np.ndarray
    declination_deg: np.ndarray
    inclination_deg: np.ndarray
    grid_variation_deg: np.ndarray
    north_rate_nT_yr: np.ndarray
    east_rate_nT_yr: np.ndarray
    down_rate_nT_yr: np.ndarray
    horizontal_rate_nT_yr: np.ndarray
    total_rate_nT_yr: np.ndarray
    declination_rate_deg_yr: np.ndarray
    inclination_rate_deg_yr: np.ndarray
    declination_uncertainty_deg: np.ndarray
    inclination_uncertainty_deg: np.ndarray
    blackout: np.ndarray       # H < 2000 nT: the compass is unreliable
    caution: np.ndarray        # H < 6000 nT (includes the blackout zone)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict with the attribute names: floats/bools for scalar results, nested lists
        otherwise; NaN (undefined grid variation) becomes ``None``."""
        out: dict[str, Any] = {}
        for item in fields(self):
            value = getattr(self, item.name)
            out[item.name] = _nan_to_none(value.tolist()) if isinstance(value, np.ndarray) else value
        return out


_ARRAY_FIELDS = tuple(item.name for item in fields(GeomagResult) if item.name != "model")
_VECTOR_FIELDS = ("north_nT", "east_nT", "down_nT", "north_rate_nT_yr", "east_rate_nT_yr", "down_rate_nT_yr")


def _nan_to_none(value: Any) -> Any:
    if isinstance(value, list):
        return [_nan_to_none(item) for item in value]
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def _check_inputs(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_km: np.ndarray, date_yr: np.ndarray) -> None:
    for name, values in (("latitude", lat_deg), ("longitude", lon_deg), ("altitude", alt_km), ("date", date_yr)):
        if not np.all(np.isfinite(values)):
            raise FieldModelError(f"{name} contains NaN or infinite values; the field model needs finite inputs")
    if np.any(np.abs(lat_deg) > 90.0):
        bad = lat_deg[np.abs(lat_deg) > 90.0].flat[0]
        raise FieldModelError(f"latitude {bad:g} deg is outside -90..90")
    outside = (alt_km < ALT_MIN_KM) | (alt_km > ALT_MAX_KM)
    if np.any(outside):
        bad = alt_km[outside].flat[0]
        raise FieldModelError(f"altitude {bad:g} km is outside the model range {ALT_MIN_KM:g} to {ALT_MAX_KM:g} km "
                              "above the WGS84 ellipsoid")


def _check_dates(key: str, date_yr: np.ndarray, allow_extrapolation: bool) -> None:
    model = load_model(key)
    outside = (date_yr < model.valid_from_yr) | (date_yr > model.valid_to_yr)
    if not np.any(outside):
        return
    bad = float(date_yr[outside].flat[0])
    window = f"{model.name}'s validity {model.valid_from_yr:.1f}-{model.valid_to_yr:.1f}"
    if allow_extrapolation:
        count = int(np.count_nonzero(outside))
        which = f"date {bad:.2f}" if count == 1 else f"{count} dates (e.g. {bad:.2f})"
        warnings.warn(f"{which} outside {window}: extrapolating the secular variation linearly; "
                      "accuracy degrades quickly outside the window", FieldModelWarning, stacklevel=3)
        return
    hint = "" if key == "igrf14" else ", or --model igrf14 for dates 1900-2030"
    raise FieldModelError(f"date {bad:.2f} is outside {window}; use --allow-extrapolation to proceed anyway{hint}")


def _wrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    """Wrap to (-180, 180]."""
    return angle_deg - 360.0 * np.ceil((angle_deg - 180.0) / 360.0)


#: the model ``model="auto"`` means, where a command chooses it: WMM2025 inside its validity window, IGRF-14 (1900-2030)
#: for a date outside it (an older log); the choice is stated
AUTO_MODELS = ("wmm2025", "igrf14")


def automatic_model(date: Any) -> tuple[str, str | None]:
    """(model, note) for ``model="auto"``: WMM2025 when ``date`` (a decimal year, date, or ISO string) lies in its
    window, else IGRF-14 with a note saying why; the one rule ``flight`` and ``heading`` follow."""
    year = float(np.min(decimal_year(date)))
    wmm = load_model(AUTO_MODELS[0])
    if wmm.valid_from_yr <= year <= wmm.valid_to_yr:
        return AUTO_MODELS[0], None
    return AUTO_MODELS[1], (f"field model IGRF-14 ({year:.2f} is outside WMM2025's window "
                            f"{wmm.valid_from_yr:g}-{wmm.valid_to_yr:g}; --model auto)")


def field(lat_deg: Any, lon_deg: Any, alt_km: Any, date: Any, model: str = "wmm2025",
          allow_extrapolation: bool = False) -> GeomagResult:
    """Main geomagnetic field from a spherical harmonic model (WMM2025, WMMHR2025 or IGRF-14).

    ``lat_deg``, ``lon_deg`` are geodetic (WGS84) degrees; ``alt_km`` is the height above the WGS84 ellipsoid
    in km (not above mean sea level: the geoid departs from the ellipsoid by up to ~100 m, worth a few nT),
    valid from -1 to 850 km.
    ``date`` is a decimal year, ``datetime.date``/``datetime.datetime``, ``numpy.datetime64`` or an ISO string
    'YYYY-MM-DD' (see ``decimal_year``). All four broadcast against each other (numpy rules).

    A date outside the model window raises ``FieldModelError``; with ``allow_extrapolation=True`` the model is
    extrapolated linearly in time and a ``FieldModelWarning`` is emitted. Latitude outside -90..90, altitude
    outside -1..850 km and NaN inputs raise ``FieldModelError``. At the geographic poles the north component
    and the declination refer to the meridian of the given longitude (the WMM convention); the grid variation
    there is independent of longitude.
    """
    key = str(model).lower()
    if key not in MODELS:
        raise FieldModelError(f"unknown field model {model!r}; choose one of {', '.join(MODELS)}")
    lat, lon, alt, date_yr = np.broadcast_arrays(np.asarray(lat_deg, dtype=float), np.asarray(lon_deg, dtype=float),
                                                 np.asarray(alt_km, dtype=float), np.asarray(decimal_year(date)))
    _check_inputs(lat, lon, alt, date_yr)
    _check_dates(key, date_yr, allow_extrapolation)
    coefficients = load_model(key)

    # One synthesis per 5-year span present among the dates (IGRF; WMM has one), which works in chunks itself;
    # the derived elements in blocks, so that every temporary stays in cache.
    lat_flat, lon_flat, alt_flat, date_flat = (a.ravel() for a in (lat, lon, alt, date_yr))
    size = lat_flat.size
    out = {name: np.empty(size, dtype=bool if name in ("blackout", "caution") else float) for name in _ARRAY_FIELDS}
    vectors = np.empty((6, size))               # the components and their rates, filled by the synthesis
    for i, name in enumerate(_VECTOR_FIELDS):
        out[name] = vectors[i]
    segments = coefficients.segment_index(date_flat)
    present = np.flatnonzero(np.bincount(segments, minlength=1))
    for segment in present:
        index = None if present.size == 1 else np.flatnonzero(segments == segment)
        members = slice(None) if index is None else index
        seg_lat, seg_lon = lat_flat[members], lon_flat[members]
        vector, rate = synthesize(coefficients, int(segment), np.radians(seg_lat), np.radians(seg_lon),
                                  alt_flat[members], date_flat[members] - coefficients.epochs_yr[segment],
                                  out=(vectors[:3], vectors[3:]) if index is None else None)
        if index is not None:
            vectors[:3, members], vectors[3:, members] = vector, rate
        count = seg_lat.size
        for start in range(0, count, _BLOCK):
            block = slice(start, min(start + _BLOCK, count))
            pick = block if index is None else index[block]
            for name, values in _elements(key, vector[:, block], rate[:, block], seg_lat[block],
                                          seg_lon[block]).items():
                out[name][pick] = values
    return GeomagResult(model=coefficients.name, **{name: out[name].reshape(lat.shape) for name in _ARRAY_FIELDS})


def _angle_of(x: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """arctan2(y, x) (rad) given r = hypot(x, y), by the half-angle tangent: numpy's arctan is twice as fast as
    its arctan2. tan(a/2) = y / (r + x) = (r - x) / y, each used where it does not cancel."""
    with np.errstate(divide="ignore", invalid="ignore"):   # the branch np.where does not take may divide by 0
        return 2.0 * np.arctan(np.where(x >= 0.0, y / (r + x), (r - x) / y))


def _elements(key: str, vector: np.ndarray, rate: np.ndarray, lat_deg: np.ndarray,
              lon_deg: np.ndarray) -> dict[str, np.ndarray]:
    """Derived elements (H, F, D, I, GV, their rates, uncertainty, zones) from the NED vector and its rate."""
    x, y, z = vector
    xdot, ydot, zdot = rate
    h2 = x * x + y * y
    h = np.sqrt(h2)
    f2 = h2 + z * z
    f = np.sqrt(f2)
    with np.errstate(divide="ignore", invalid="ignore"):   # H = 0 exactly: D and its rate are undefined
        h_hdot = x * xdot + y * ydot
        hdot = h_hdot / h
        fdot = (h_hdot + z * zdot) / f
        ddot = np.degrees((x * ydot - y * xdot) / h2)
        idot = np.degrees((h * zdot - z * hdot) / f2)
        d_const, d_coef, i_unc = _ERROR_MODELS[key]
        d_unc = np.sqrt(d_const ** 2 + (d_coef / h) ** 2)
        declination = np.degrees(_angle_of(x, y, h))
        inclination = np.degrees(np.arctan(z / h))        # h >= 0: no quadrant to resolve
    grid = np.full(h.shape, np.nan)
    north, south = lat_deg >= GRID_LAT_DEG, lat_deg <= -GRID_LAT_DEG
    grid[north] = _wrap_deg(declination[north] - lon_deg[north])
    grid[south] = _wrap_deg(declination[south] + lon_deg[south])
    return dict(     # the components and their rates themselves are in place already (``field``)
        horizontal_nT=h, total_nT=f,
        declination_deg=declination, inclination_deg=inclination, grid_variation_deg=grid,
        horizontal_rate_nT_yr=hdot,
        total_rate_nT_yr=fdot, declination_rate_deg_yr=ddot, inclination_rate_deg_yr=idot,
        declination_uncertainty_deg=d_unc, inclination_uncertainty_deg=i_unc,
        blackout=h < BLACKOUT_H_NT, caution=h < CAUTION_H_NT)
