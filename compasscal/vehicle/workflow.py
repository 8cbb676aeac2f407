"""The guided workflow: which method, which steps, the reference check, the plan file and the report."""

from __future__ import annotations

import datetime as _dt
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import quality as _quality
from ..calibrate import FIELD_RANGE_UT, MAX_HEADING_ERROR_DEG, run_calibration
from ..calibration import Calibration
from ..errors import CompassCalError, FitRefused, InputError
from ..recording import Recording
from . import core, methods
from .methods import METHODS, MethodResult, Site

RECORDING_KEYS = ("bench", "bench_level", "turn", "vehicle_level", "reference")
PATH_KEYS = RECORDING_KEYS + ("output", "report")
INPUT_KEYS = ("units", "columns", "accel_units", "gyro_units", "instance", "axes", "accel_axes")
PLAN_KEYS = PATH_KEYS + INPUT_KEYS + ("method", "lat", "lon", "alt_km", "date", "heading_deg", "heading_std_deg",
                                      "gain", "field_model", "bench_model", "compare", "max_heading_error")
DEFAULT_HEADING_STD_DEG = 0.5


# ---------------------------------------------------------------------------------------------------- plan
def load_plan(path: str | os.PathLike) -> dict[str, Any]:
    """Read a TOML plan; recording (and output/report) paths are resolved against the plan's folder."""
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            text = handle.read(_MAX_PLAN_BYTES + 1)
    except FileNotFoundError:
        raise InputError(f"{path}: no such plan file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a TOML plan") from None
    if len(text) > _MAX_PLAN_BYTES:
        raise InputError(f"{path}: over {_MAX_PLAN_BYTES >> 10} kB, not a vehicle plan")
    try:
        data = tomllib.loads(text.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise InputError(f"{path}: not UTF-8 text; save the plan as UTF-8 TOML") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not a valid TOML plan ({exc})") from None
    except RecursionError:
        raise InputError(f"{path}: nested too deeply to be a vehicle plan") from None
    if "vehicle" in data and isinstance(data["vehicle"], dict):  # a [vehicle] table is accepted too
        data = {**{k: v for k, v in data.items() if k != "vehicle"}, **data["vehicle"]}
    unknown = sorted(set(data) - set(PLAN_KEYS))
    if unknown:
        raise InputError(f"{path}: unknown key(s) {', '.join(unknown)}; a plan may hold {', '.join(PLAN_KEYS)}")
    for key, value in data.items():
        kinds = _PLAN_TYPES.get(key, (str,))
        # TOML's true/false are Python bools, which are ints: "lat = true" must not become latitude 1.0
        if isinstance(value, bool) and bool not in kinds or not isinstance(value, kinds):
            wanted = _KIND_NAMES.get(kinds, "a string")
            raise InputError(f"{path}: {key} must be {wanted}, got {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise InputError(f"{path}: {key} must be a finite number, got {value!r}")
    folder = path.resolve().parent
    for key in PATH_KEYS:
        if key in data:
            p = Path(data[key]).expanduser()
            data[key] = str(p if p.is_absolute() else folder / p)
    if isinstance(data.get("date"), _dt.datetime):
        data["date"] = data["date"].date().isoformat()
    elif isinstance(data.get("date"), _dt.date):
        data["date"] = data["date"].isoformat()
    if "method" in data and data["method"] not in METHODS:
        raise InputError(f"{path}: method {data['method']!r} is not one of {', '.join(METHODS)}")
    return data


#: the type each plan key may have (default: a string)
_NUMBER = (int, float)
_PLAN_TYPES: dict[str, tuple[type, ...]] = {
    **{k: _NUMBER for k in ("lat", "lon", "alt_km", "heading_deg", "heading_std_deg", "gain",
                            "max_heading_error")},
    "instance": (int,), "compare": (bool,), "date": (str, _dt.date, int, float),
}
_KIND_NAMES = {_NUMBER: "a number", (int,): "a whole number", (bool,): "true or false",
               (str, _dt.date, int, float): "a date (YYYY-MM-DD) or a decimal year"}
_MAX_PLAN_BYTES = 1 << 20


def _positive(option: str, value: Any, unit: str) -> float:
    """A positive finite number, or InputError naming the option."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{option} must be a number ({unit}), got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise InputError(f"{option} must be a positive finite number ({unit}), got {x:g}")
    return x


def check_heading(heading_deg: Any) -> tuple[float, str | None]:
    """A true heading in deg: -180..360 is accepted (GNSS receivers report -180..180 or 0..360) and wrapped into
    [0, 360) with a note when it changed; anything else is refused as a mistake rather than wrapped silently."""
    try:
        h = float(heading_deg)
    except (TypeError, ValueError):
        raise InputError(f"--heading must be a number of degrees, got {heading_deg!r}") from None
    if not (math.isfinite(h) and -180.0 <= h <= 360.0):
        raise InputError(f"--heading {h:g} is outside -180..360 deg: give the true heading clockwise from true "
                         "north, 0..360 (or -180..180)")
    w = h % 360.0
    if w == 360.0:  # h % 360 of a tiny negative number
        w = 0.0
    return w, (None if w == h else f"--heading {h:g} deg taken as {w:g} deg (0..360)")


def check_location(lat: Any, lon: Any, alt_km: Any) -> None:
    """Refuse an impossible --lat / --lon / --alt-km by option name (the field model checks the altitude range)."""
    for option, value, lo, hi, what in (("--lat", lat, -90.0, 90.0, "deg north"),
                                        ("--lon", lon, -180.0, 360.0, "deg east")):
        if value is None:
            continue
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise InputError(f"{option} must be a number ({what}), got {value!r}") from None
        if not (math.isfinite(x) and lo <= x <= hi):
            raise InputError(f"{option} {x:g} is outside {lo:g}..{hi:g} ({what})")
    if alt_km is not None:
        try:
            a = float(alt_km)
        except (TypeError, ValueError):
            raise InputError(f"--alt-km must be a number (km), got {alt_km!r}") from None
        if not math.isfinite(a):
            raise InputError(f"--alt-km must be finite (km above the WGS84 ellipsoid), got {a:g}")


def resolve_site(lat: float | None, lon: float | None, alt_km: float | None, date: Any, recordings: dict,
                 model: str = "wmm2025") -> tuple[Site | None, list[str]]:
    notes: list[str] = []
    fix = None
    for rec in recordings.values():
        if rec is not None and rec.gps is not None:
            fix = rec.gps
            break
    if lat is None or lon is None:
        if fix is None:
            return None, notes
        lat, lon = fix.lat_deg, fix.lon_deg
        alt_km = fix.alt_km if alt_km is None else alt_km
        notes.append(f"location from the log's GPS fix: {lat:.5f}, {lon:.5f}")
    if date is None:
        if fix is not None and fix.time is not None:
            date = str(np.datetime_as_string(fix.time, unit="D"))
            notes.append(f"date from the log's GPS time: {date}")
        else:
            date = _dt.datetime.now(_dt.timezone.utc).date().isoformat()
            notes.append(f"no date given: using today ({date}) for the field model")
    return Site(float(lat), float(lon), float(alt_km or 0.0), date, model), notes


# ---------------------------------------------------------------------------------------------------- result
@dataclass
class VehicleResult:
    calibration: Calibration
    method: str
    result: MethodResult
    alternatives: dict[str, MethodResult | str] = field(default_factory=dict)
    reference: Calibration | None = None
    comparison: dict[str, dict] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    bench: core.Bench | None = None
    prepared: dict[str, core.Prepared | None] = field(default_factory=dict)

    def text(self) -> str:
        r = self.result
        u = r.units
        lines = [f"compasscal vehicle: method {self.method}"]
        lines += ["  " + s for s in r.steps]
        lines.append(f"  result: total offset {methods._fmt(r.offset, r.offset_std)} {u}")
        if r.vehicle_hard_iron is not None:
            lines.append(f"          = sensor offset {methods._fmt(r.sensor_offset)} + vehicle hard iron "
                         f"{methods._fmt(r.vehicle_hard_iron)}")
        ph = self.calibration.quality.get("predicted_heading_error_deg") or {}
        if ph.get("level") is not None:
            lines.append(f"  predicted 1-sigma heading error from the calibration's uncertainty: level "
                         f"{ph['level']:.3g} deg, at 30 deg tilt {ph['tilt30']:.3g} deg")
        for a in r.assumptions:
            lines.append(f"  assumes: {a}")
        if self.comparison:
            lines.append("  check against the full rotation (--reference):")
            for name, c in self.comparison.items():
                lines.append(f"    {name:<14} offset difference {methods._fmt(np.asarray(c['difference']))} {u} "
                             f"(|dz| = {abs(c['difference'][2]):.2f} = {c['z_difference_pct']:.2f}% of F; "
                             f"RMS {c['sigmas']:.1f} sigma over x, y, z)")
        alts = {k: v for k, v in self.alternatives.items() if k != self.method}
        if alts:
            lines.append("  other methods:")
            for name, alt in alts.items():
                if isinstance(alt, MethodResult):
                    lines.append(f"    {name:<14} offset {methods._fmt(alt.offset, alt.offset_std)}")
                else:
                    lines.append(f"    {name:<14} not possible: {alt}")
        for n in self.notes:
            lines.append(f"  note: {n}")
        for w in self.calibration.warnings:
            lines.append(f"  warning: {w}")
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------- run
def _default_method(preps: dict[str, core.Prepared | None], site: Site | None, heading_deg) -> str:
    bench, turn = preps.get("bench"), preps.get("turn")
    if bench is not None:
        if bench.recording.has_accel and turn is not None and turn.has_gravity:
            return "tilt-aware"
        return "paper"
    if turn is not None:
        return "turn-only"
    if preps.get("vehicle_level") is not None and heading_deg is not None:
        return "known-heading"
    raise InputError("nothing to calibrate: give the paper's four recordings (--bench, --bench-level, --turn, "
                     "--vehicle-level), or --turn with the location and date (turn-only), or --vehicle-level with "
                     "--heading (known-heading)")


def run_method(name: str, preps: dict, bench: core.Bench | None, site: Site | None, *, heading_deg=None,
               heading_std_deg: float = DEFAULT_HEADING_STD_DEG, gain: float | None = None) -> MethodResult:
    if name in ("paper", "tilt-aware") and bench is None:
        raise InputError(f"method {name}: step 1 (--bench) is missing; the bench rotation gives the scale factors "
                         "(use --method turn-only or known-heading without it)")
    if name == "paper":
        return methods.paper(bench, preps.get("bench_level"), preps.get("turn"), preps.get("vehicle_level"))
    if name == "tilt-aware":
        return methods.tilt_aware(bench, preps.get("turn"), preps.get("vehicle_level"), preps.get("bench_level"))
    if name == "turn-only":
        return methods.turn_only(preps.get("turn"), site, gain=gain)
    if name == "known-heading":
        return methods.known_heading(preps.get("vehicle_level"), site, heading_deg, heading_std_deg=heading_std_deg,
                                     bench=bench, gain=gain)
    raise InputError(f"unknown method {name!r}; use one of {', '.join(METHODS)}")


#: what to do when a method's fit is too uncertain, per method
_REMEDY = {
    "paper": "record longer, truly level poses and a slow full turn, or use --method tilt-aware",
    "tilt-aware": "record a slower turn with the accelerometer and more bench orientations",
    "turn-only": ("drive slow, complete circles on level ground away from steel and traffic (the field must not "
                  "change between circles), add --bench for tilt-aware, or give --gain"),
    "known-heading": "give a more accurate --heading (GNSS or a surveyed line) and record the pose longer",
}


def judge(result: MethodResult, max_heading_error_deg: float = MAX_HEADING_ERROR_DEG) -> dict[str, Any]:
    """Refuse (FitRefused) a method result that is implausible or too uncertain; return its predicted heading error.

    The threshold applies to the level figure: a vehicle that cannot be tipped over operates near level (the
    30-deg figure is reported, not judged). Implausible: scales differing more than ``core.MAX_SCALE_RATIO``
    (singular values of W), a non-positive determinant, or -- in physical units -- a field seen by the fit outside
    ``compasscal.calibrate.FIELD_RANGE_UT``."""
    name = result.method
    W = np.asarray(result.matrix, dtype=float)
    if not (np.all(np.isfinite(W)) and np.all(np.isfinite(result.offset))):
        raise FitRefused(f"method {name}: the fit did not converge to finite numbers; {_REMEDY[name]}")
    det = float(np.linalg.det(W))
    if det <= 0:
        raise FitRefused(f"method {name}: the fitted matrix has a non-positive determinant (a negated or collapsed "
                         f"solution); {_REMEDY[name]}")
    sv = np.linalg.svd(W, compute_uv=False)
    if sv[0] / sv[-1] > core.MAX_SCALE_RATIO:
        raise FitRefused(f"method {name}: implausible fit: its scales differ {sv[0] / sv[-1]:.1f}x (more than "
                         f"{core.MAX_SCALE_RATIO:g}x is not soft iron); {_REMEDY[name]}")
    to_ut = methods._physical(result.units)
    if to_ut is not None:
        seen = result.field_strength / det ** (1.0 / 3.0) * to_ut
        if not FIELD_RANGE_UT[0] <= seen <= FIELD_RANGE_UT[1]:
            raise FitRefused(f"method {name}: implausible field strength {seen:.1f} uT seen by the fit (Earth's "
                             f"field is {FIELD_RANGE_UT[0]:g}-{FIELD_RANGE_UT[1]:g} uT): check --units, or move the "
                             "compass away from steel")
    pred = _quality.predicted_heading_error_deg(result.offset, result.matrix, result.covariance,
                                                result.field_strength, result.dip_deg)
    level = pred.get("level")
    if level is not None and (not np.isfinite(level) or level > max_heading_error_deg):
        raise FitRefused(f"method {name}: predicted 1-sigma heading error {level:.3g} deg (level) > "
                         f"--max-heading-error {max_heading_error_deg:g} deg: the data determine the calibration too "
                         f"poorly; {_REMEDY[name]}, or raise --max-heading-error")
    return pred


#: a method whose offset differs from the --reference full rotation by more (RMS z-score over x, y, z) is refused
REFERENCE_MAX_SIGMA = 5.0


def compare_to_reference(result: MethodResult, ref: Calibration) -> dict[str, Any]:
    diff = result.offset - ref.offset
    var = np.diag(result.offset_cov).copy()
    if ref.covariance is not None:
        var += np.diag(ref.covariance)[:3]
    sig = float(np.sqrt(np.sum(diff ** 2 / np.where(var > 0, var, np.inf)) / 3.0))
    F = float(ref.field_strength)
    Wm = result.matrix / result.field_strength
    Wr = ref.matrix / ref.field_strength
    return {"difference": diff, "difference_std": np.sqrt(var), "z_difference_pct": 100 * abs(diff[2]) / F,
            "difference_pct_of_field": 100 * np.abs(diff) / F, "sigmas": sig,
            "matrix_relative_difference": float(np.linalg.norm(Wm - Wr) / np.linalg.norm(Wr)),
            "reference_offset": ref.offset}


def run_vehicle(recordings: dict[str, Recording | None], *, method: str | None = None, lat: float | None = None,
                lon: float | None = None, alt_km: float | None = None, date: Any = None,
                heading_deg: float | None = None, heading_std_deg: float | None = None, gain: float | None = None,
                field_model: str = "wmm2025", bench_model: str = "full", compare: bool = False,
                max_heading_error_deg: float | None = None) -> VehicleResult:
    """Run the vehicle procedure on recordings keyed bench, bench_level, turn, vehicle_level, reference.

    Every method's result is judged (``judge``): refused when implausible or when its predicted level heading error
    exceeds ``max_heading_error_deg`` (default ``compasscal.calibrate.MAX_HEADING_ERROR_DEG``)."""
    max_heading_error_deg = MAX_HEADING_ERROR_DEG if max_heading_error_deg is None else float(max_heading_error_deg)
    _positive("--max-heading-error", max_heading_error_deg, "deg")
    if gain is not None:
        gain = _positive("--gain", gain, "raw units per uT")
    if heading_std_deg is not None:
        heading_std_deg = _positive("--heading-std", heading_std_deg, "deg")
    early_notes: list[str] = []
    if heading_deg is not None:
        heading_deg, note = check_heading(heading_deg)
        if note:
            early_notes.append(note)
    check_location(lat, lon, alt_km)
    unknown = sorted(set(recordings) - set(RECORDING_KEYS))
    if unknown:
        raise InputError(f"unknown recording name(s) {', '.join(unknown)}; use {', '.join(RECORDING_KEYS)}")
    if method is not None and method not in METHODS:
        raise InputError(f"unknown method {method!r}; use one of {', '.join(METHODS)}")
    heading_std_deg = DEFAULT_HEADING_STD_DEG if heading_std_deg is None else float(heading_std_deg)
    preps = {k: core.prepare(k, recordings.get(k)) for k in RECORDING_KEYS}
    units = {p.recording.units for k, p in preps.items() if p is not None}
    if len(units) > 1:
        raise InputError(f"the recordings are in different units ({', '.join(sorted(units))}); record them all the "
                         "same way or pass --units")
    site, notes = resolve_site(lat, lon, alt_km, date, recordings, field_model)
    notes[:0] = early_notes
    chosen = method or _default_method(preps, site, heading_deg)
    if method is None:
        notes.append(f"method {chosen} chosen ({'accelerometer data present' if chosen == 'tilt-aware' else 'default for the recordings given'})")
    bench = core.bench_step(preps["bench"], model=bench_model) if preps["bench"] is not None else None
    kw = dict(heading_deg=heading_deg, heading_std_deg=heading_std_deg, gain=gain)
    result = run_method(chosen, preps, bench, site, **kw)
    judge(result, max_heading_error_deg)
    alternatives: dict[str, MethodResult | str] = {chosen: result}
    if compare:
        for name in METHODS:
            if name == chosen:
                continue
            try:
                alternatives[name] = run_method(name, preps, bench, site, **kw)
                judge(alternatives[name], max_heading_error_deg)
            except CompassCalError as err:
                alternatives[name] = str(err)
    reference = None
    comparison: dict[str, dict] = {}
    if preps["reference"] is not None:
        try:
            reference = run_calibration(preps["reference"].recording, model="full").calibration
        except CompassCalError as err:
            raise type(err)(f"{core.STEP_NAMES['reference']}: the full rotation of the mounted compass could not be "
                            f"calibrated: {err}") from None
        for name, alt in alternatives.items():
            if isinstance(alt, MethodResult):
                comparison[name] = compare_to_reference(alt, reference)
        mine = comparison.get(chosen)
        if mine is not None and mine["sigmas"] > REFERENCE_MAX_SIGMA:
            raise FitRefused(f"method {chosen}: its offset differs from the full rotation (--reference) by "
                             f"{methods._fmt(np.asarray(mine['difference']))}, {mine['sigmas']:.1f} sigma (RMS over "
                             f"x, y, z; at most {REFERENCE_MAX_SIGMA:g} accepted): a step is wrong (known heading, "
                             "mounting, a moved compass) -- or calibrate the reference recording itself")
    cal = _calibration(result, alternatives, comparison, notes, bench, site)
    cal.quality["max_heading_error_deg"] = max_heading_error_deg
    return VehicleResult(calibration=cal, method=chosen, result=result, alternatives=alternatives,
                         reference=reference, comparison=comparison, notes=notes, bench=bench, prepared=preps)


def _calibration(result: MethodResult, alternatives: dict, comparison: dict, notes: list[str],
                 bench: core.Bench | None, site: Site | None) -> Calibration:
    q: dict[str, Any] = {"vehicle_method": result.method, "steps": list(result.steps),
                         "assumptions": list(result.assumptions), "offset_std": result.offset_std}
    if result.sensor_offset is not None:
        q["sensor_offset"] = result.sensor_offset
        q["vehicle_hard_iron"] = result.vehicle_hard_iron
    q.update({f"method_{k}": v for k, v in result.quality.items()})
    q["predicted_heading_error_deg"] = _quality.predicted_heading_error_deg(
        result.offset, result.matrix, result.covariance, result.field_strength, result.dip_deg)
    if result.dip_deg is not None:
        q["dip_deg"] = result.dip_deg
    if comparison:
        q["reference_check"] = comparison
    q["methods"] = {k: ({"offset": v.offset, "offset_std": v.offset_std} if isinstance(v, MethodResult)
                        else {"refused": v}) for k, v in alternatives.items()}
    meta: dict[str, Any] = {"vehicle": {"method": result.method}}
    if site is not None:
        meta["vehicle"]["site"] = {"lat": site.lat_deg, "lon": site.lon_deg, "alt_km": site.alt_km,
                                   "date": str(site.date), "field_model": site.model}
    if bench is not None:
        meta["vehicle"]["bench_model"] = bench.run.calibration.model
    q["notes"] = list(notes)
    return result.calibration(quality=q, warnings=list(result.warnings), metadata=meta)


# ---------------------------------------------------------------------------------------------------- report
def write_vehicle_report(vr: VehicleResult, directory: str | os.PathLike) -> Path:
    """An HTML page (compasscal.report machinery) with every step, the methods side by side, the reference check,
    the turn's horizontal field before/after; plus the bench rotation's own calibration report in ``bench/``."""
    from ..report import Figure, Section, esc, num, table, write_page
    from ..report.figures import decimate, new_figure, to_png

    directory = Path(directory)
    r = vr.result
    u = r.units
    rows = [["total offset " + a, num(r.offset[i], f"offset_{a}"), num(r.offset_std[i], f"offset_std_{a}")]
            for i, a in enumerate("xyz")]
    if r.sensor_offset is not None:
        rows += [["sensor offset " + a, num(r.sensor_offset[i], f"sensor_offset_{a}"), "<td></td>"]
                 for i, a in enumerate("xyz")]
        rows += [["vehicle hard iron " + a, num(r.vehicle_hard_iron[i], f"vehicle_hard_iron_{a}"), "<td></td>"]
                 for i, a in enumerate("xyz")]
    summary = table(rows, ["quantity", f"value ({u})", "1-sigma"], cells_are_html=True)
    steps = "<ol>" + "".join(f"<li>{esc(s)}</li>" for s in r.steps) + "</ol>"
    steps += "<p>Assumes: " + "; ".join(esc(a) for a in r.assumptions) + "</p>"
    mrows = []
    for name, alt in vr.alternatives.items():
        if isinstance(alt, MethodResult):
            c = vr.comparison.get(name)
            mrows.append([esc(name)] + [num(alt.offset[i], f"{name}_offset_{a}") for i, a in enumerate("xyz")]
                         + [num(float(np.max(alt.offset_std)), f"{name}_offset_std_max")]
                         + ([num(float(np.max(np.abs(c["difference"]))), f"{name}_reference_difference")] if c
                            else ["<td>n/a</td>"]))
        else:
            mrows.append([esc(name), f'<td colspan="5">{esc(alt)}</td>'])
    mtable = table(mrows, ["method", "offset x", "offset y", "offset z", "largest 1-sigma",
                           "largest |difference| from the reference"], cells_are_html=True)
    warn = "".join(f'<div class="warning">{esc(w)}</div>' for w in vr.calibration.warnings) or "<p>None.</p>"
    sections = [Section("Result", summary, anchor="result"), Section("Steps", steps, anchor="steps"),
                Section("Methods side by side", mtable, anchor="methods"),
                Section("Warnings", warn, anchor="warnings")]
    turn = vr.prepared.get("turn")
    if turn is not None:
        idx = decimate(len(turn.mag))
        raw = turn.mag[idx]
        cal = vr.calibration.apply(raw)
        fig = new_figure(10, 4.5)
        ax1, ax2 = fig.subplots(1, 2)
        ax1.plot(raw[:, 0], raw[:, 1], ".", ms=2)
        ax1.plot([r.offset[0]], [r.offset[1]], "r+", ms=12)
        ax1.set_title("turn: raw horizontal readings and the fitted offset")
        ax1.set_xlabel(f"mx ({u})")
        ax1.set_ylabel(f"my ({u})")
        ax1.set_aspect("equal", "datalim")
        ax2.plot(np.linalg.norm(cal, axis=1) / vr.calibration.field_strength, ".", ms=2)
        ax2.set_title("turn: |b| / F after calibration")
        ax2.set_xlabel("sample")
        sections.append(Section("Turn", "", [Figure("turn", to_png(fig), "The turn before/after calibration")],
                                anchor="turn"))
    if vr.bench is not None:
        # the bench's own report first, so the page never links to a page that is not there
        from ..report import write_calibration_report
        write_calibration_report(vr.bench.run, directory / "bench", title="Step 1: bench rotation of the module")
        sections.insert(2, Section("Step 1: bench rotation", (
            '<p>The module\'s own calibration from the bench rotation (scale factors, sensor offset, dip, coverage) '
            'has its full report: <a href="bench/index.html">bench/index.html</a>.</p>'), anchor="bench"))
    return write_page(directory, f"Vehicle calibration: {r.method}", sections)
