"""Compass health per vehicle, from the fleet dataset's rows (pure functions: no I/O, no cluster).

Each vehicle's compasses are compared with their own history: the newest calibration against the median of the
earlier ones, per (vehicle, job, compass instance) in log-time order (by path for logs without GPS time).
Findings:

- offset drift: the newest offsets minus the history's median, in units of the fits' sigma (the newest fit's offset
  sigma and the history's median sigma, added in quadrature), flagged beyond ``drift_sigma`` sigma when the change
  is also at least ``drift_min_ut`` (a sigma-significant change too small to move the heading is not news);
- growing interference: the motor-current (or throttle) term's magnitude against its history's median, flagged
  when it grew by ``interference_ratio`` and by ``interference_sigma`` of its sigma;
- compasses disagreeing: the median angle between two compasses' calibrated fields over the newest flight beyond
  ``disagreement_deg``;
- field anomaly at a site: a log's calibrated field strength (or, for flight fits, which fix the field to the
  model, the held-back residual) far from the median of every log at the same site (lat/lon to ``site_deg``);
- the newest log of a compass failed (refused or error);
- the newest calibration of a compass carries a verdict short of a full calibration (a flight that barely turned:
  offsets from the model field at one attitude, not checked by rotation), which the operator acts on as on a
  refusal: fly turns to verify.

Calibrations in raw counts (no counts-per-unit scale) are judged against the same compass's earlier calibrations in
counts only, in sigma, with the drift floor taken as the same share of the compass's own fitted field strength as
``drift_min_ut`` is of the Earth's field there: the model's intensity at the logs' sites (lat/lon and log date), or,
where the rows give no site, a mid-range Earth field (``Trend.reference_field``; the page states which); they are never compared with calibrations in physical units, nor
with other vehicles at a site (``Trend.units`` says which; the page states it).

Each finding's ``severity`` is its value over its threshold (1 = at the threshold); a vehicle's score is its worst
severity, and ``fleet_health`` lists the vehicles with findings first, worst first.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.errors import CompassCalError
from ..core.limits import EARTH_FIELD_WMM_UT
from ..core.units import normalise_unit, unit_to_ut
from ..quality.verdict import HEADING_DISAGREEMENT_DEG, consistency_from_angle


#: the trends' unit when the calibrations are in a physical unit (each converted); raw counts stay "counts"
PHYSICAL_UNITS = "mGauss"
#: a mid-range Earth field (the geometric middle of the WMM range): scales the drift floor into raw counts
MID_FIELD_UT = float(np.sqrt(EARTH_FIELD_WMM_UT[0] * EARTH_FIELD_WMM_UT[1]))

#: the finding of a calibration whose own verdict is short of a full calibration (``flight.still.STILL_VERDICT``)
VERDICT_KIND = "offsets not checked by rotation"


@dataclass(frozen=True)
class HealthThresholds:
    """Where a finding starts (severity 1); ``fleet_health(rows, HealthThresholds(...))`` applies others.

    :ivar drift_sigma: offset drift, in units of the fits' sigma
    :ivar drift_min_ut: offset drift, the smallest change of the offset vector flagged (uT)
    :ivar interference_ratio: growing interference: the newest term over its history's median
    :ivar interference_sigma: growing interference: the growth in units of the newest term's sigma
    :ivar disagreement_deg: two compasses' calibrated fields apart by more than this over the newest flight
    :ivar field_anomaly_pct: calibrate: field strength this far (%) from the site's median
    :ivar residual_anomaly_ratio: flight: held-back residual this many times the site's median
    :ivar site_deg: logs within this of each other in latitude and longitude are one site
    :ivar min_site_logs: logs a site needs before its anomalies are judged
    """

    drift_sigma: float = 5.0
    #: 0.5 uT moves the heading up to 1.4 deg in a 20 uT horizontal field
    drift_min_ut: float = 0.5
    interference_ratio: float = 1.5
    interference_sigma: float = 3.0
    #: the firmware's pre-arm consistency checks allow far more (``compasscal.quality.verdict``: 60 / 90 deg); beyond this
    #: the heading of one compass is suspect -- the same threshold ``flight`` and its report state
    disagreement_deg: float = HEADING_DISAGREEMENT_DEG
    field_anomaly_pct: float = 5.0
    residual_anomaly_ratio: float = 3.0
    site_deg: float = 0.01                 # about 1 km
    min_site_logs: int = 3


@dataclass
class Finding:
    """One thing wrong with one vehicle's compass.

    :ivar vehicle: the vehicle (the rows' ``vehicle``)
    :ivar instance: the compass instance (None for a log that failed as a whole)
    :ivar kind: "offset drift", "growing interference", "compasses disagree", "field anomaly", "latest log
        refused", "latest log error" or "offsets not checked by rotation" (the calibration's own verdict)
    :ivar severity: the value over its threshold (1 = at the threshold)
    :ivar message: one line for the operator
    :ivar source: the log it was found in
    """

    vehicle: str
    instance: int | None
    kind: str
    severity: float
    message: str
    source: str = ""


@dataclass
class Trend:
    """One compass's calibrations in one unit, in log-time order (offsets and interference in ``units``: mGauss, or
    raw counts for calibrations without a counts-per-unit scale; interference per A or unit throttle).

    :ivar job: "flight" or "calibrate"
    :ivar instance: the compass instance
    :ivar log_time: each log's UTC time (ISO 8601; None without GPS time)
    :ivar source: each log's path or URL
    :ivar offset: (n, 3) hard-iron offsets, in ``units``
    :ivar offset_std: (n, 3) their sigmas, NaN where the fit gave no covariance
    :ivar interference: (n,) the interference term's magnitude, NaN without the term
    :ivar interference_std: (n,) the norm of its per-axis sigmas
    :ivar interference_signal: "current" (per A) or "throttle" (per unit throttle), per log
    :ivar residual_mgauss: (n,) held-back (flight) or radial (calibrate) residual
    :ivar drift_sigma: (n,) each calibration's offsets against the median of those before it, in sigma
    :ivar verdict: each calibration's own verdict beyond accepted (the dataset's ``verdict``), None for a full one
    :ivar units: "mGauss" (``PHYSICAL_UNITS``: every calibration converted) or "counts" (raw counts as logged)
    :ivar field_strength: (n,) each calibration's fitted field strength in ``units``, NaN where unknown
    :ivar site_field_ut: (n,) the model's field intensity at each log's site and date (uT; NaN where the row gives
        none, and for trends in a physical unit, which need none)
    """

    job: str
    instance: int | None
    log_time: list[str | None]
    source: list[str]
    offset: np.ndarray                   # (n, 3)
    offset_std: np.ndarray               # (n, 3), NaN where the fit gave no covariance
    interference: np.ndarray             # (n,) magnitude, NaN without the term
    interference_std: np.ndarray         # (n,) norm of the per-axis sigmas: bounds the magnitude's sigma
    interference_signal: list[str | None]  # "current" (per A) or "throttle" (per unit throttle)
    residual_mgauss: np.ndarray          # (n,)
    drift_sigma: np.ndarray              # (n,) each calibration against the median of those before it
    verdict: list[str | None] = field(default_factory=list)
    units: str = PHYSICAL_UNITS
    field_strength: np.ndarray = field(default_factory=lambda: np.zeros(0))
    site_field_ut: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def reference_field(self) -> tuple[float, bool]:
        """(uT, from the model): the Earth field a raw-counts drift floor is scaled by: the median of the model's
        intensities at the logs' sites where any is known, else ``MID_FIELD_UT`` (False)."""
        known = self.site_field_ut[np.isfinite(self.site_field_ut)]
        return (float(np.median(known)), True) if known.size else (MID_FIELD_UT, False)

    @property
    def drift_floor(self) -> float:
        """What 1 uT of ``HealthThresholds.drift_min_ut`` is in ``units``: 10 mGauss, or in raw counts the same
        share of the compass's median fitted field as 1 uT is of the Earth's field there (``reference_field``; NaN
        without a fitted field: then sigma alone judges)."""
        if self.units == PHYSICAL_UNITS:
            return 10.0
        fitted = self.field_strength[np.isfinite(self.field_strength)]
        return float(np.median(fitted)) / self.reference_field[0] if fitted.size else float("nan")


@dataclass
class VehicleHealth:
    """One vehicle's findings (worst first) and its compasses' trends.

    :ivar vehicle: the vehicle
    :ivar logs: its logs (distinct sha256)
    :ivar ok_rows: its ok rows (one per log and compass)
    :ivar failed_rows: its refused and error rows
    :ivar findings: what needs attention, worst first
    :ivar trends: one per (job, compass instance)
    """

    vehicle: str
    logs: int
    ok_rows: int
    failed_rows: int
    findings: list[Finding] = field(default_factory=list)
    trends: list[Trend] = field(default_factory=list)

    @property
    def score(self) -> float:
        """The worst finding's severity (0 without findings)."""
        return max((f.severity for f in self.findings), default=0.0)

    @property
    def needs_attention(self) -> bool:
        """A finding at or beyond its threshold."""
        return self.score >= 1.0


def unit_class(units: str | None) -> str:
    """The unit a row's numbers are compared in: "mGauss" for every physical unit (converted), else the raw unit
    ("counts"): counts compare only with counts of the same compass, having no scale to anything else."""
    try:
        return PHYSICAL_UNITS if unit_to_ut(str(units)) is not None else normalise_unit(str(units))
    except CompassCalError:   # no unit recorded (or one this version does not know): compares with its like only
        return f"{units} (unknown unit)"


def _value(value: Any, units: str | None) -> float:
    """A row's number in its ``unit_class``: physical units converted to mGauss, raw counts as they are."""
    if value is None:
        return float("nan")
    try:
        size_ut = unit_to_ut(str(units))
    except CompassCalError:
        size_ut = None
    return float(value) * (10.0 * size_ut if size_ut is not None else 1.0)


def _median(values: np.ndarray) -> np.ndarray:
    """Per column, the median of the finite entries (NaN for a column without one, and no All-NaN warning)."""
    return np.array([np.median(col[np.isfinite(col)]) if np.isfinite(col).any() else np.nan for col in values.T])


def site_field_ut(row: dict[str, Any]) -> float:
    """The model's field intensity (uT) at a row's site (lat/lon, at the ellipsoid: the rows carry no altitude, and
    1 km moves it ~0.05 %) on its log's date (auto: WMM2025, IGRF-14 outside its window); NaN where the row has no
    site or GPS time, or the models do not cover it."""
    lat, lon, when = row.get("lat_deg"), row.get("lon_deg"), row.get("log_time")
    if lat is None or lon is None or not when:
        return float("nan")
    from ..geomag import automatic_model, field as model_field   # only for trends in counts: no load otherwise
    date = str(when)[:10]   # the day: the field moves ~0.1 % a year
    try:
        return float(model_field(lat, lon, 0.0, date, model=automatic_model(date)[0]).total_nT) / 1000.0
    except CompassCalError:   # a date or site outside every model
        return float("nan")


def _order(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted(rows, key=lambda r: (r.get("log_time") or "", r.get("source") or ""))


def trend(rows: list[dict[str, Any]]) -> Trend:
    """The ok rows of one (vehicle, job, instance), in order, with every calibration's drift against the median
    of those before it (NaN for the first and where the sigmas are unknown)."""
    rows = _order(rows)
    n = len(rows)
    classes = {unit_class(r.get("units")) for r in rows}
    if len(classes) != 1:
        raise ValueError(f"one trend needs rows in one unit, got {sorted(classes)}")
    units = classes.pop()
    off = np.array([[_value(r.get(f"offset_{a}"), r.get("units")) for a in "xyz"] for r in rows]).reshape(n, 3)
    std = np.array([[_value(r.get(f"offset_std_{a}"), r.get("units")) for a in "xyz"] for r in rows]).reshape(n, 3)
    inter, inter_std = (np.array([np.linalg.norm([_value(r.get(f"{name}_{a}"), r.get("units")) for a in "xyz"])
                                  for r in rows]) for name in ("interference", "interference_std"))
    drift = np.full(n, np.nan)
    for i in range(1, n):
        sigma = np.hypot(std[i], _median(std[:i])) if np.isfinite(std[:i]).any() else std[i]
        with np.errstate(invalid="ignore", divide="ignore"):
            z = np.abs(off[i] - _median(off[:i])) / sigma
            drift[i] = np.max(z[np.isfinite(z)]) if np.isfinite(sigma).all() and np.isfinite(z).any() else np.nan
    return Trend(rows[0]["job"], rows[0].get("instance"), [r.get("log_time") for r in rows],
                 [r.get("source") or "" for r in rows], off, std, inter, inter_std,
                 [r.get("interference_signal") for r in rows],
                 np.array([r.get("residual_mgauss") if r.get("residual_mgauss") is not None else np.nan
                           for r in rows], dtype=float), drift, [r.get("verdict") or None for r in rows],
                 units, np.array([_value(r.get("field_strength"), r.get("units")) for r in rows]),
                 np.array([site_field_ut(r) if units != PHYSICAL_UNITS else np.nan for r in rows], dtype=float))


def _compass_findings(vehicle: str, tr: Trend, th: HealthThresholds) -> list[Finding]:
    out: list[Finding] = []
    last = len(tr.source) - 1
    where = f"compass {tr.instance} ({tr.job}" + ("" if tr.units == PHYSICAL_UNITS else f", in {tr.units}") + ")"
    if tr.verdict and tr.verdict[last]:   # at the threshold, as a refusal: the operator has something to do
        out.append(Finding(vehicle, tr.instance, VERDICT_KIND, 1.0, f"{where}: {tr.verdict[last]}", tr.source[last]))
    if last >= 1:
        z = tr.drift_sigma[last]
        # the page and its plots speak mGauss (the threshold is set in uT: 1 uT = 10 mGauss) or the logs' raw counts
        floor = tr.drift_floor * th.drift_min_ut
        if np.isfinite(z) and z >= th.drift_sigma:   # a finite z: every offset and sigma is known
            change = float(np.linalg.norm(np.nan_to_num(tr.offset[last] - _median(tr.offset[:last]))))
            if change >= floor or not np.isfinite(floor):   # NaN (counts without a field): sigma alone judges
                out.append(Finding(vehicle, tr.instance, "offset drift", float(z / th.drift_sigma),
                                   f"{where}: offsets moved {change:.1f} {tr.units} ({z:.1f} sigma) from the median "
                                   f"of {last} earlier calibration(s)", tr.source[last]))
        # only terms of the same signal compare: mGauss per A and per unit throttle are different quantities
        signal = tr.interference_signal[last]
        c = tr.interference
        same = np.array([s == signal for s in tr.interference_signal[:last]], dtype=bool)
        prev = np.nanmedian(c[:last][same]) if np.isfinite(c[:last][same]).any() else np.nan
        if np.isfinite(c[last]) and np.isfinite(prev) and prev > 0:
            ratio = c[last] / prev
            sigma = tr.interference_std[last]
            z_c = (c[last] - prev) / sigma if np.isfinite(sigma) and sigma > 0 else np.inf
            if ratio >= th.interference_ratio and z_c >= th.interference_sigma:
                out.append(Finding(vehicle, tr.instance, "growing interference",
                                   float(min(ratio / th.interference_ratio, z_c / th.interference_sigma)),
                                   f"{where}: interference term {c[last]:.2f} {tr.units} per "
                                   f"{'A' if signal == 'current' else 'unit throttle'}, {ratio:.1f}x its earlier "
                                   f"median {prev:.2f}", tr.source[last]))
    return out


def _trends(rows: list[dict[str, Any]]) -> list[Trend]:
    # one trend per unit too: a compass logged in counts and (after a scale was set) in uT is two histories
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if r.get("status") == "ok":
            groups[(r["job"], r.get("instance"), unit_class(r.get("units")))].append(r)
    return [trend(groups[k]) for k in sorted(groups, key=lambda k: (k[0], -1 if k[1] is None else k[1],
                                                                   k[2] != PHYSICAL_UNITS, k[2]))]


def _compass_name(row: dict[str, Any]) -> str:
    return row["job"] if row.get("instance") is None else f"compass {row['instance']} ({row['job']})"


def _failed_findings(vehicle: str, rows: list[dict[str, Any]]) -> list[Finding]:
    """The newest log of each (job, instance) failed: a compass that no longer calibrates is news."""
    newest: dict[tuple, dict[str, Any]] = {}
    for r in _order(rows):
        newest[(r["job"], r.get("instance"))] = r
    return [Finding(vehicle, r.get("instance"), f"latest log {r['status']}", 1.0,
                    f"{_compass_name(r)}: {r.get('message') or r['status']}", r.get("source") or "")
            for r in newest.values() if r.get("status") != "ok"]


def _disagreement(vehicle: str, rows: list[dict[str, Any]], th: HealthThresholds) -> list[Finding]:
    flights = [r for r in _order(rows) if r.get("status") == "ok" and r.get("compass_disagreement_deg") is not None]
    if not flights:
        return []
    newest_log = flights[-1]["sha256"]
    out = []
    for r in flights:
        angle = r["compass_disagreement_deg"]
        if r["sha256"] == newest_log and angle >= th.disagreement_deg:
            verdict = consistency_from_angle(angle)
            kind = "compasses inconsistent" if verdict.inconsistent else "compasses disagree"
            out.append(Finding(vehicle, r.get("instance"), kind, angle / th.disagreement_deg,
                               verdict.sentence(f"compass {r.get('instance')} and its farthest partner, newest "
                                                "flight"), r.get("source") or ""))
    return out


def site_anomalies(rows: list[dict[str, Any]], th: HealthThresholds = HealthThresholds()) -> list[Finding]:
    """Logs whose field strength (calibrate) or held-back residual (flight) is far from the median of every log
    at the same site, over the whole fleet (a site needs ``min_site_logs`` logs)."""
    sites: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        # raw counts have no scale to the site's other compasses: left out (the page says so)
        if r.get("status") == "ok" and r.get("lat_deg") is not None and r.get("lon_deg") is not None \
                and unit_class(r.get("units")) == PHYSICAL_UNITS:
            sites[(round(r["lat_deg"] / th.site_deg), round(r["lon_deg"] / th.site_deg), r["job"])].append(r)
    out = []
    for (lat_i, lon_i, job), group in sites.items():
        if len({r["sha256"] for r in group}) < th.min_site_logs:
            continue
        where = f"site {lat_i * th.site_deg:.2f}, {lon_i * th.site_deg:.2f}"
        if job == "calibrate":
            f = np.array([_value(r.get("field_strength"), r.get("units")) for r in group])
            median = np.nanmedian(f) if np.isfinite(f).any() else np.nan
            for r, v in zip(group, f):
                pct = 100 * abs(v - median) / median if np.isfinite(v) and median > 0 else 0.0
                if pct >= th.field_anomaly_pct:
                    out.append(Finding(r["vehicle"], r.get("instance"), "field anomaly", pct / th.field_anomaly_pct,
                                       f"field {v:.0f} mGauss is {pct:.0f} % from the {median:.0f} mGauss median of "
                                       f"{len(group)} calibrations at {where}", r.get("source") or ""))
        else:
            res = np.array([r.get("residual_mgauss") or np.nan for r in group], dtype=float)
            median = np.nanmedian(res) if np.isfinite(res).any() else np.nan
            for r, v in zip(group, res):
                ratio = v / median if np.isfinite(v) and median > 0 else 0.0
                if ratio >= th.residual_anomaly_ratio:
                    out.append(Finding(r["vehicle"], r.get("instance"), "field anomaly",
                                       ratio / th.residual_anomaly_ratio,
                                       f"held-back residual {v:.1f} mGauss is {ratio:.1f}x the {median:.1f} mGauss "
                                       f"median of {len(group)} flights at {where}", r.get("source") or ""))
    return out


def fleet_health(rows: list[dict[str, Any]], thresholds: HealthThresholds = HealthThresholds()) -> list[VehicleHealth]:
    """Every vehicle's health from the dataset's rows (already reduced to the newest row per log with
    ``dataset.latest``), the vehicles that need attention first, worst first, then by name."""
    by_vehicle: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by_vehicle[r.get("vehicle") or "?"].append(r)
    sites = defaultdict(list)
    for f in site_anomalies(rows, thresholds):
        sites[f.vehicle].append(f)
    out = []
    for vehicle, vrows in by_vehicle.items():
        trends = _trends(vrows)
        findings = [f for tr in trends for f in _compass_findings(vehicle, tr, thresholds)]
        findings += _disagreement(vehicle, vrows, thresholds) + _failed_findings(vehicle, vrows) + sites[vehicle]
        findings.sort(key=lambda f: -f.severity)
        out.append(VehicleHealth(vehicle, len({r["sha256"] for r in vrows}),
                                 sum(r.get("status") == "ok" for r in vrows),
                                 sum(r.get("status") != "ok" for r in vrows), findings, trends))
    out.sort(key=lambda v: (-v.score if v.needs_attention else 0.0, v.vehicle))
    return out
