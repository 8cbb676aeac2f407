"""One compass's samples for the in-flight fit: the raw field paired with the logged attitude, the model field
along the track and the interference signal -- with the inputs checked as ``calibrate`` checks its own: a date
against the log's GPS time (which wins), a GPS position of 0, 0 (no fix) left out."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..geometry.quaternions import QuaternionRotations
from ..geometry.slerp import AttitudeSlerp, rotate
from ..geomag import decimal_year
from ..geomag import field as geomag_field
from ..geomag import automatic_model
from ..data.preprocess import too_few_samples
from ..io import resample
from ..core.units import convert_field
from .inputs import FlightLog

MAX_GEOMAG_POINTS = 200        # the model field is evaluated at this many points along the track, then interpolated
#: a --date further than this (years) from the log's own GPS time is a mistake, not a choice, and is named: the
#: field model changes by ~0.1 deg a year, so a wrong epoch turns the expected field (issue 22: --date 1900.0 on a
#: 2026 flight, used, moved the fitted rotation 1.07 deg off the truth)
MAX_DATE_DISAGREEMENT_YR = 1.0
#: |lat| and |lon| below this (deg) together are a receiver without a fix reporting 0, 0
NO_FIX_DEG = 1e-6
#: magnetometer samples within the logged attitude below which no in-flight fit is tried (a refusal, exit 3)
MIN_FLIGHT_SAMPLES = 20


@dataclass(frozen=True)
class FlightSamples:
    """One compass's samples with everything the fit needs, at the magnetometer times."""

    t_s: np.ndarray
    raw: np.ndarray               # (n, 3) in ``units`` (raw, or as logged in residual mode)
    field_ned: np.ndarray         # (n, 3) model field, same units
    attitude: AttitudeSlerp       # R_body_to_ned as a function of time
    signal: np.ndarray | None     # current (A) or throttle (0-1) at t_s
    signal_name: str | None
    units: str
    residual_mode: bool
    declination_deg: float
    notes: tuple[str, ...] = ()
    #: where and when the model field was evaluated, as a message names it ("" where not known)
    site: str = ""
    #: the field model the model field was evaluated with (``geomag.MODELS`` key; "" where not known)
    field_model: str = ""

    def expected_body(self, lag_s: float = 0.0, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """The model field in the body frame; ``lag_s`` > 0: the magnetometer lags the attitude by that much."""
        return self.to_body(self.field_ned[rows], lag_s, rows)

    def to_body(self, ned: np.ndarray, lag_s: float = 0.0, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """NED vectors (one per selected row) into the body frame at the magnetometer times (minus the lag)."""
        return rotate(self._quaternions(lag_s, rows), ned, inverse=True)

    def to_ned(self, body: np.ndarray, lag_s: float = 0.0, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Body vectors (one per selected row) into NED at the magnetometer times (minus the lag): the inverse of
        ``to_body``."""
        return rotate(self._quaternions(lag_s, rows), body)

    def ned_to_body(self, lag_s: float = 0.0, rows: np.ndarray | slice = slice(None)) -> QuaternionRotations:
        """R_body_to_ned^T at the magnetometer times (minus the lag): slerp once, apply to several vectors (scipy's
        Rotation API, ``geometry.quaternions``)."""
        return QuaternionRotations.from_quat(self._quaternions(lag_s, rows), scalar_first=True).inv()

    @cached_property
    def _quaternions_lag0(self) -> np.ndarray:
        # the fit asks for the attitude at lag 0 several times (checks, orientation, lag search, yaw nuisance); a
        # new FlightSamples (dataclasses.replace, e.g. without the disturbed rows) starts without this cache
        return self.attitude.quaternions(self._clipped(0.0, slice(None)))

    def _clipped(self, lag_s: float, rows: np.ndarray | slice) -> np.ndarray:
        return np.clip(self.t_s[rows] - lag_s, self.attitude.times[0], self.attitude.times[-1])

    @cached_property
    def _quaternions_at(self) -> dict[float, np.ndarray]:
        return {}

    def _quaternions(self, lag_s: float, rows: np.ndarray | slice) -> np.ndarray:
        if lag_s == 0.0:
            return self._quaternions_lag0[rows]
        if not (isinstance(rows, slice) and rows == slice(None)):
            return self.attitude.quaternions(self._clipped(lag_s, rows))
        # every sample at the fitted lag: the fit and then the heading check ask for it (issue 23); one lag kept
        cache = self._quaternions_at
        if float(lag_s) not in cache:
            cache.clear()
            cache[float(lag_s)] = self.attitude.quaternions(self._clipped(lag_s, rows))
        return cache[float(lag_s)]


def _date_of(log: FlightLog, date: Any, notes: list[str]) -> float:
    """The flight's decimal year: the log's own GPS time where it has one (``date`` is for logs without; one that
    disagrees by more than MAX_DATE_DISAGREEMENT_YR is named in a note and not used), else ``date``."""
    given = None
    if date is not None:
        given = float(decimal_year(date))
        if not np.isfinite(given):
            raise InputError(f"--date {date} is not a date")
    if log.utc_at_zero is None:
        if given is None:
            raise InputError(f"{log.source}: the log has no GPS time: pass --date YYYY-MM-DD for the field model")
        return given
    mid = 0.5 * (log.attitude_t_s[0] + log.attitude_t_s[-1])
    logged = float(decimal_year(log.utc_at_zero + np.timedelta64(int(mid * 1e3), "ms")))
    if given is not None and abs(given - logged) > MAX_DATE_DISAGREEMENT_YR:
        notes.append(f"--date {date} ({given:.2f}) is {abs(given - logged):.1f} years from the log's own GPS time "
                     f"({logged:.2f}): the log's time is used for the field model")
    elif given is not None:   # --date is for logs without GPS time (its help): said, not silently dropped
        notes.append(f"--date {given:.2f} ignored: the log has its own GPS time ({logged:.2f}), which the field "
                     "model uses")
    return logged


def with_fix(positions: np.ndarray) -> np.ndarray:
    """Which rows of ``positions`` (n, >= 2: lat_deg, lon_deg, ...) are a GPS fix: finite, and not the 0, 0 a
    receiver without a fix reports (NO_FIX_DEG)."""
    pos = np.asarray(positions, dtype=np.float64)
    return np.all(np.isfinite(pos), axis=1) & ~((np.abs(pos[:, 0]) < NO_FIX_DEG) & (np.abs(pos[:, 1]) < NO_FIX_DEG))


def _track(log: FlightLog, position: tuple[float, float, float] | None, t: np.ndarray,
           notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(times, lat/lon/alt) of the points the field model is evaluated at; a GPS at 0, 0 has no fix."""
    if log.position is not None:
        pos = log.position.values
        fix = with_fix(pos)
        if fix.any():
            if not fix.all():
                notes.append(f"{np.count_nonzero(~fix)} of {fix.size} GPS positions at 0, 0 (no fix) left out of the "
                             "field model")
            pt_all, pv_all = log.position.t_s[fix], pos[fix]
            if position is not None:   # --lat/--lon are for logs without a position (their help): said, not dropped
                lat, lon = (float(v) for v in np.median(pv_all[:, :2], axis=0))
                notes.append(f"--lat/--lon ignored: the log has its own GPS fix (median {lat:.2f}, {lon:.2f}), which "
                             "the field model uses")
            idx = np.unique(np.linspace(0, pt_all.size - 1, MAX_GEOMAG_POINTS).astype(int))
            return pt_all[idx], pv_all[idx]
        if position is None:
            raise InputError(f"{log.source}: the log's GPS reports 0, 0 throughout (no fix): pass --lat, --lon (and "
                             "--alt-km) of the flight for the field model")
    if position is not None:
        return np.array([t[0], t[-1]]), np.array([position, position], dtype=np.float64)
    raise InputError(f"{log.source}: the log has no position: pass --lat, --lon (and --alt-km) for the field model")


def prepare_samples(log: FlightLog, instance: int, *, signal: str | None = "auto", date: Any = None,
                    position: tuple[float, float, float] | None = None, model: str = "auto",
                    allow_extrapolation: bool = False) -> FlightSamples:
    """Pair compass ``instance`` with the attitude, the model field and the interference signal.

    ``signal``: "current", "throttle", None (no interference term) or "auto" (current if logged, else throttle).
    ``position``: (lat_deg, lon_deg, alt_km) when the log has none.
    """
    if instance not in log.mags:
        raise InputError(f"{log.source}: no compass instance {instance} (the log has "
                         f"{', '.join(map(str, sorted(log.mags)))})")
    mag = log.mags[instance]
    notes: list[str] = []
    inside = (mag.t_s >= log.attitude_t_s[0]) & (mag.t_s <= log.attitude_t_s[-1]) & np.all(np.isfinite(mag.field), 1)
    t, raw = mag.t_s[inside], mag.field[inside]
    if t.size < MIN_FLIGHT_SAMPLES:
        raise too_few_samples(t.size, MIN_FLIGHT_SAMPLES, f"an in-flight fit of compass {instance}",
                              "log a flight (magnetometer samples within the logged attitude)",
                              f" in {log.source}")
    if signal == "auto":
        signal = "current" if log.current_a is not None else ("throttle" if log.throttle is not None else None)
    s = None
    if signal is not None:
        series = log.signal(signal)
        if series is None:
            raise InputError(f"{log.source}: no {signal} in the log (current: BAT/CURR, battery_status, SYS_STATUS; "
                             "throttle: CTUN, actuator_controls_0, VFR_HUD); choose --signal none")
        s = resample(series.t_s, series.values, t, max_gap_s=2.0)[:, 0]
        ok = np.isfinite(s)
        if np.count_nonzero(ok) < 0.5 * t.size:
            raise InputError(f"{log.source}: the {signal} ({series.source}) covers only {np.mean(ok):.0%} of the "
                             "flight; choose --signal none")
        t, raw, s = t[ok], raw[ok], s[ok]
    # the model field along the track, evaluated at a few points and interpolated (it changes by nT over km)
    year = _date_of(log, date, notes)
    pt, pv = _track(log, position, t, notes)
    if model == "auto":   # WMM inside its window, IGRF-14 for older logs (1900-2030)
        model, why = automatic_model(year)
        notes += [why] if why else []
    res = geomag_field(pv[:, 0], pv[:, 1], pv[:, 2], year, model=model, allow_extrapolation=allow_extrapolation)
    ned_nt = np.column_stack([res.north_nT, res.east_nT, res.down_nT])
    ned = convert_field(ned_nt, "nT", mag.units)
    field_ned = np.column_stack([np.interp(t, pt, ned[:, j]) for j in range(3)])
    slerp = AttitudeSlerp(log.attitude_t_s, log.attitude)
    if mag.residual_mode:
        notes.append(f"compass {instance}: {mag.topic} is calibrated onboard; the fit is a residual correction")
    where = "given" if log.position is None or not with_fix(log.position.values).any() else "the log's GPS"
    site = f"lat {pv[0, 0]:.2f}, lon {pv[0, 1]:.2f} ({where}), year {float(year):.2f}"
    return FlightSamples(t, raw, field_ned, slerp, s, signal, mag.units, mag.residual_mode,
                         float(np.median(res.declination_deg)), tuple(notes), site, model)



__all__ = ["MAX_GEOMAG_POINTS", "MAX_DATE_DISAGREEMENT_YR", "NO_FIX_DEG", "FlightSamples", "prepare_samples",
           "with_fix"]
