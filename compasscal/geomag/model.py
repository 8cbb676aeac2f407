"""Public entry point: ``field()`` evaluates a geomagnetic model at arrays of points and dates."""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..core.errors import FieldModelError
from .coefficients import MODELS, SphericalHarmonicModel, load_model
from .dates import decimal_year
from .parallel import partition, run_parts, thread_count
from .synthesis import Workspace, chunk_points, synthesize, workspace

ALT_MIN_KM = -1.0           # WMM validity in height above the WGS84 ellipsoid
ALT_MAX_KM = 850.0
BLACKOUT_H_NT = 2000.0      # WMM report: compass unreliable where H < 2000 nT ("blackout zone") ...
CAUTION_H_NT = 6000.0       # ... and to be used with caution where H < 6000 nT
GRID_LAT_DEG = 55.0         # grid variation is defined poleward of +-55 deg (polar stereographic grids)

# Error model: (declination constant deg, declination coefficient nT, inclination deg).
# D uncertainty = sqrt(c^2 + (k / H)^2). WMM2025: WMM2025 technical report. WMMHR2025: 0.25 deg / 5205 nT and
# I = 0.19 deg, as NOAA's own `wmmhr` package lists them (1.2.4, uncertainty.py: D_OFFSET 0.25, D_COEF 5205,
# I 0.19) and pygeomag 1.1.0 uses them for the WMMHR2025 error model. IGRF-14 publishes no error model: the WMM2025 one is used as an approximation (IGRF and WMM agree
# to ~100 nT around 2025; the uncertainty of IGRF for past epochs is larger and not represented).
_ERROR_MODELS = {"wmm2025": (0.26, 5417.0, 0.20), "wmmhr2025": (0.25, 5205.0, 0.19), "igrf14": (0.26, 5417.0, 0.20)}

#: whose error model a field-model error term is stated with, for the model a fit used (``error_model_basis``)
_ERROR_MODEL_BASIS = {
    "wmm2025": "WMM2025, its error model",
    "wmmhr2025": "WMMHR2025, with WMM2025's X/Y/Z error model (WMMHR2025's own, smaller, is not tabulated per "
                 "component here)",
    "igrf14": "IGRF-14, which publishes no error model: WMM2025's stands for it (IGRF and WMM agree to ~100 nT "
              "around 2025, and for a past epoch it is a lower bound)"}


def error_model_basis(model: str) -> str:
    """The model a fit used and the error model its field-model error term is stated with (``_ERROR_MODEL_BASIS``):
    a term must not quote WMM2025's error model as if the fit had used WMM2025."""
    return _ERROR_MODEL_BASIS.get(str(model).lower(), f"{model}, with WMM2025's error model (it publishes none here)")


#: points per block of the derived elements, written straight into the result arrays with a few reused (block,)
#: scratch arrays: fresh temporaries per block cost glibc a heap trim and its page faults each time (at 8192 points,
#: a dozen live 64 KiB temporaries made the elements cost twice their arithmetic, issue 23)
_BLOCK = 4096
_RAD2DEG = 180.0 / math.pi     # the constant np.degrees multiplies by: the same rounding, without its slower loop
_DEG2RAD = math.pi / 180.0     # and np.radians'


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
_FLAGS = ("blackout", "caution")


def _nan_to_none(value: Any) -> Any:
    if isinstance(value, list):
        return [_nan_to_none(item) for item in value]
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def _within(values: np.ndarray, low: float, high: float) -> bool:
    """All of ``values`` in [low, high] (NaN is not), by two reductions: no temporary array."""
    return values.size == 0 or bool(low <= values.min() and values.max() <= high)


def _check_inputs(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_km: np.ndarray, date_yr: np.ndarray) -> None:
    big = float(np.finfo(float).max)                     # finite: within +-big
    if (_within(lat_deg, -90.0, 90.0) and _within(lon_deg, -big, big) and _within(alt_km, ALT_MIN_KM, ALT_MAX_KM)
            and _within(date_yr, -big, big)):
        return                                           # the common case; otherwise find which rule failed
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
    if _within(date_yr, model.valid_from_yr, model.valid_to_yr):
        return
    outside = (date_yr < model.valid_from_yr) | (date_yr > model.valid_to_yr)
    if not np.any(outside):
        return
    bad = float(date_yr[outside].flat[0])
    window = f"{model.name}'s validity {model.valid_from_yr:.1f}-{model.valid_to_yr:.1f}"
    shown = _date_text(bad, model.valid_from_yr, model.valid_to_yr)
    if allow_extrapolation:
        count = int(np.count_nonzero(outside))
        which = f"date {shown}" if count == 1 else f"{count} dates (e.g. {shown})"
        warnings.warn(f"{which} outside {window}: extrapolating the secular variation linearly; "
                      "accuracy degrades quickly outside the window", FieldModelWarning, stacklevel=3)
        return
    hint = "" if key == "igrf14" else ", or --model igrf14 for dates 1900-2030"
    raise FieldModelError(f"date {shown} is outside {window}; use --allow-extrapolation to proceed anyway{hint}")


def _decimal_text(year: float, valid_from: float, valid_to: float) -> str:
    """A decimal year outside the window with 2 digits, or as many more as it takes to read as outside it."""
    digits = 2
    while digits < 12 and valid_from <= round(year, digits) <= valid_to:
        digits += 1
    return f"{year:.{digits}f}"


def _date_text(year: float, valid_from: float, valid_to: float) -> str:
    """A decimal year outside ``valid_from``-``valid_to`` as its UTC instant (to the second) and as a decimal year
    with as many digits as it takes to read as outside the window (2024-12-31T23:59 is 2025.00 to 2 digits: a
    contradiction beside "2025.0-2030.0")."""
    decimal = _decimal_text(year, valid_from, valid_to)
    if not 1.0 <= year < 10_000.0:   # a year no calendar date of four digits holds: the decimal alone
        return decimal
    try:
        start = np.datetime64(f"{math.floor(year):04d}-01-01", "us")
        length = (np.datetime64(f"{math.floor(year) + 1:04d}-01-01", "us") - start).astype(np.int64)
        # to the millisecond (a decimal year carries ~1e-13 of float rounding), then shown to the second it is in
        instant = start + np.timedelta64(int(round((year - math.floor(year)) * length / 1000.0)), "ms")
    except (ValueError, OverflowError):
        return decimal
    return f"{np.datetime_as_string(instant, unit='s')} (decimal year {decimal})"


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
    return AUTO_MODELS[1], (f"field model IGRF-14 ({_decimal_text(year, wmm.valid_from_yr, wmm.valid_to_yr)} is "
                            "outside WMM2025's window "
                            f"{wmm.valid_from_yr:g}-{wmm.valid_to_yr:g}; --field-model auto)")


def field(lat_deg: Any, lon_deg: Any, alt_km: Any, date: Any, model: str = "wmm2025",
          allow_extrapolation: bool = False, threads: int | None = None) -> GeomagResult:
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

    Calls of ``2 * parallel.MIN_POINTS_PER_THREAD`` points or more run on up to ``parallel.MAX_THREADS`` threads
    when cores are free at the time (``parallel.thread_count``), with results identical to the bit to a serial
    call; ``threads=1``, or the environment variable ``COMPASSCAL_FIELD_THREADS=1``, runs serially, and a larger
    value sets the threads whatever the load.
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
    # The results are rows of two arrays (float, bool) rather than 20 arrays: numpy backs an allocation of 4 MiB
    # or more with huge pages, so a large call takes a few page faults instead of one per 4 KiB (issue 23: the
    # faults cost a sixth of a 2e5-point call). The components and their rates come first: the synthesis's output.
    floats = _VECTOR_FIELDS + tuple(name for name in _DERIVED if name not in _FLAGS)
    float_rows, flag_rows = np.empty((len(floats), size)), np.empty((len(_FLAGS), size), dtype=bool)
    out = {name: float_rows[i] for i, name in enumerate(floats)} | {name: flag_rows[i] for i, name in
                                                                  enumerate(_FLAGS)}
    vectors = float_rows[:len(_VECTOR_FIELDS)]     # (6, size): filled by the synthesis
    if len(coefficients.epochs_yr) == 1:            # WMM: one segment, no search over 2e5 dates (1.5 ms)
        segments, present = np.zeros(0, dtype=int), np.zeros(1, dtype=int)
    else:
        segments = coefficients.segment_index(date_flat)
        present = np.flatnonzero(np.bincount(segments, minlength=1))
    for segment in present:
        index = None if present.size == 1 else np.flatnonzero(segments == segment)
        members = slice(None) if index is None else index
        inputs = (lat_flat[members], lon_flat[members], alt_flat[members],
                  date_flat[members] - coefficients.epochs_yr[segment])
        count = inputs[0].size
        # parts of the points on a few threads (parallel.py: the same results for any number), each thread with
        # its own workspace; one segment (every WMM date) writes into the result rows themselves
        results = (vectors[:3], vectors[3:], out) if index is None else (np.empty((3, count)), np.empty((3, count)),
                                                                         None)
        segment_part = functools.partial(_part, key, coefficients, int(segment), inputs, results, index, out)
        run_parts(partition(count, chunk_points(coefficients.nmax)), segment_part,
                  functools.partial(_part_state, coefficients.nmax, count), thread_count(count, threads))
    return GeomagResult(model=coefficients.name, **{name: out[name].reshape(lat.shape) for name in _ARRAY_FIELDS})


def _part_state(nmax: int, count: int) -> tuple[Workspace, _Scratch]:
    """One thread's workspaces: the synthesis's and the elements' scratch arrays."""
    return workspace(nmax, count), _Scratch(min(_BLOCK, count))


def _part(key: str, coefficients: SphericalHarmonicModel, segment: int, inputs: tuple[np.ndarray, ...],
          results: tuple[np.ndarray, np.ndarray, dict[str, np.ndarray] | None], index: np.ndarray | None,
          out: dict[str, np.ndarray], state: tuple[Workspace, _Scratch], part: slice) -> None:
    """One part of a segment's points: synthesis, then the derived elements in blocks (their temporaries stay in
    cache). ``results``: the segment's (vector, rate) arrays, and the result rows when they are the segment's
    own (``index`` None), else the segment's rows are scattered to ``index`` in ``out`` and ``out``'s vectors."""
    ws, scratch = state
    lat, lon, alt, dt_yr = (values[part] for values in inputs)
    vector, rate, rows = results
    synthesize(coefficients, segment, lat * _DEG2RAD, lon * _DEG2RAD, alt, dt_yr,
               out=(vector[:, part], rate[:, part]), ws=ws)
    for start in range(part.start, part.stop, _BLOCK):
        block = slice(start, min(start + _BLOCK, part.stop))
        local = slice(block.start - part.start, block.stop - part.start)
        if rows is not None:
            _elements(key, vector[:, block], rate[:, block], lat[local], lon[local],
                      {name: rows[name][block] for name in _DERIVED}, scratch)
            continue
        values = {name: np.empty(block.stop - block.start, dtype=out[name].dtype) for name in _DERIVED}
        _elements(key, vector[:, block], rate[:, block], lat[local], lon[local], values, scratch)
        assert index is not None
        where = index[block]
        for name, column in values.items():
            out[name][where] = column
        for name, row in zip(_VECTOR_FIELDS, (*vector[:, block], *rate[:, block])):
            out[name][where] = row


def _angle_of(x: np.ndarray, y: np.ndarray, r: np.ndarray, out: np.ndarray | None = None,
              scratch: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """arctan2(y, x) (rad) given r = hypot(x, y), by the half-angle tangent: numpy's arctan is twice as fast as
    its arctan2. tan(a/2) = y / (r + x) = (r - x) / y, each used where it does not cancel. ``out`` and
    ``scratch`` (two float arrays and a bool array of the same length) are used when given."""
    out = np.empty_like(x) if out is None else out
    east, west, right = (np.empty_like(x), np.empty_like(x), np.empty(x.shape, dtype=bool)) if scratch is None \
        else scratch
    with np.errstate(divide="ignore", invalid="ignore"):   # the branch np.where does not take may divide by 0
        np.divide(y, np.add(r, x, out=east), out=east)
        np.divide(np.subtract(r, x, out=west), y, out=west)
    np.greater_equal(x, 0.0, out=right)
    np.copyto(out, west)
    np.copyto(out, east, where=right)
    np.arctan(out, out=out)
    out *= 2.0
    return out


class _Scratch:
    """Reused (block,) arrays of ``_elements``."""

    def __init__(self, size: int) -> None:
        self.arrays = [np.empty(size) for _ in range(4)]
        self.masks = [np.empty(size, dtype=bool) for _ in range(2)]

    def take(self, size: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        return [a[:size] for a in self.arrays], [m[:size] for m in self.masks]


#: the elements ``_elements`` computes (the components and their rates are the synthesis's output)
_DERIVED = tuple(name for name in _ARRAY_FIELDS if name not in _VECTOR_FIELDS)


def _elements(key: str, vector: np.ndarray, rate: np.ndarray, lat_deg: np.ndarray, lon_deg: np.ndarray,
              out: dict[str, np.ndarray], scratch: _Scratch) -> None:
    """Derived elements (H, F, D, I, GV, their rates, uncertainty, zones) from the NED vector and its rate, written
    into ``out`` (one (block,) array per name of ``_DERIVED``); the same arithmetic, operation for operation, as
    the plain expressions in the comments."""
    x, y, z = vector
    xdot, ydot, zdot = rate
    (h2, f2, s1, s2), (m1, m2) = scratch.take(x.shape[0])
    h, f = out["horizontal_nT"], out["total_nT"]
    hdot, ddot, idot = out["horizontal_rate_nT_yr"], out["declination_rate_deg_yr"], out["inclination_rate_deg_yr"]
    np.multiply(x, x, out=h2)
    h2 += np.multiply(y, y, out=s1)                       # h2 = x x + y y
    np.sqrt(h2, out=h)
    np.multiply(z, z, out=f2)
    np.add(h2, f2, out=f2)                                # f2 = h2 + z z
    np.sqrt(f2, out=f)
    with np.errstate(divide="ignore", invalid="ignore"):   # H = 0 exactly: D and its rate are undefined
        h_hdot = np.multiply(x, xdot, out=s2)
        h_hdot += np.multiply(y, ydot, out=s1)            # x xdot + y ydot
        np.divide(h_hdot, h, out=hdot)
        h_hdot += np.multiply(z, zdot, out=s1)
        np.divide(h_hdot, f, out=out["total_rate_nT_yr"])   # (h_hdot + z zdot) / f
        np.multiply(x, ydot, out=s1)
        s1 -= np.multiply(y, xdot, out=s2)
        np.divide(s1, h2, out=ddot)
        ddot *= _RAD2DEG                                  # degrees((x ydot - y xdot) / h2)
        np.multiply(h, zdot, out=s1)
        s1 -= np.multiply(z, hdot, out=s2)
        np.divide(s1, f2, out=idot)
        idot *= _RAD2DEG                                  # degrees((h zdot - z hdot) / f2)
        d_const, d_coef, i_unc = _ERROR_MODELS[key]
        d_unc = np.divide(d_coef, h, out=out["declination_uncertainty_deg"])
        np.multiply(d_unc, d_unc, out=d_unc)
        np.add(d_const ** 2, d_unc, out=d_unc)
        np.sqrt(d_unc, out=d_unc)                         # sqrt(d_const^2 + (d_coef / h)^2)
        declination = _angle_of(x, y, h, out=out["declination_deg"], scratch=(s1, s2, m1))
        declination *= _RAD2DEG
        inclination = np.divide(z, h, out=out["inclination_deg"])
        np.arctan(inclination, out=inclination)
        inclination *= _RAD2DEG                           # degrees(arctan(z / h)): h >= 0, no quadrant to resolve
    out["inclination_uncertainty_deg"][...] = i_unc
    np.less(h, BLACKOUT_H_NT, out=out["blackout"])
    np.less(h, CAUTION_H_NT, out=out["caution"])
    # grid variation poleward of +-55 deg: D - lon in the north, D + lon in the south, NaN between
    grid = out["grid_variation_deg"]
    np.sign(lat_deg, out=s1)
    np.multiply(lon_deg, s1, out=s1)
    np.subtract(declination, s1, out=grid)                # D - lon (north), D - (-lon) = D + lon (south)
    _wrap_deg(grid, out=grid, scratch=s2)
    np.abs(lat_deg, out=s1)
    np.less(s1, GRID_LAT_DEG, out=m2)
    grid[m2] = np.nan


def _wrap_deg(angle_deg: np.ndarray, out: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """Wrap to (-180, 180]: ``angle - 360 ceil((angle - 180) / 360)``, into ``out`` (``scratch``: the same shape)."""
    turns = np.subtract(angle_deg, 180.0, out=scratch)
    turns /= 360.0
    np.ceil(turns, out=turns)
    turns *= 360.0
    return np.subtract(angle_deg, turns, out=out)
