"""The guided workflow: which method, which steps, the reference check, the plan file and the report."""

from __future__ import annotations

import datetime as _dt
import math
import os
import sys

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10 (ROS 2 Humble): the same parser as the tomli package
    import tomli as tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..quality import figures as _quality
from ..data.calibration import Calibration
from ..core.errors import CompassCalError, FitRefused, InputError
from ..core.small_file import read_small_file
from ..estimators.gravity import Prepared
from ..pipeline import MAX_HEADING_ERROR_DEG, run_joint_or_full
from ..data.recording import Recording, site_from_gps
from ..geomag import automatic_model
from .common import MethodResult, Site, fmt_vector, wmm
from .handedness import check_dip_sign, check_reference_heading, check_turn_handedness
from .known_heading import known_heading
from .methods import METHODS
from .paper import paper
from .prediction import prediction_lines, vehicle_prediction
from .steps import MAX_SCALE_RATIO, STEP_NAMES, Bench, bench_step, prepare
from .tilt_aware import tilt_aware
from .turn_only import turn_only
from .z_sign import check_mounted_z_sign

RECORDING_KEYS = ("bench", "bench_level", "turn", "vehicle_level", "reference")
PATH_KEYS = RECORDING_KEYS + ("output", "report")
INPUT_KEYS = ("units", "columns", "accel_units", "gyro_units", "instance", "axes", "accel_axes")
PLAN_KEYS = PATH_KEYS + INPUT_KEYS + ("method", "lat", "lon", "alt_km", "date", "heading_deg", "heading_std_deg",
                                      "gain", "field_model", "bench_model", "compare", "max_heading_error")
DEFAULT_HEADING_STD_DEG = 0.5


# ---------------------------------------------------------------------------------------------------- plan
def load_plan(path: str | os.PathLike) -> dict[str, Any]:
    """Read a TOML plan; recording (and output/report) paths are resolved against the plan's folder. An empty path
    (``report = ""``) is refused: resolved against the folder it would name the folder itself (a report written
    into it, a folder read as a recording); leave the key out for none."""
    path = Path(path)
    if path.is_file() and path.suffix.lower() in (".csv", ".bin", ".ulg", ".tlog", ".bag", ".db3", ".mcap"):
        raise InputError(f"{path}: a recording, not a TOML plan: give it as --turn {path} (or --bench, "
                         "--bench-level, --vehicle-level)")   # `compasscal vehicle turn.csv`
    text = read_small_file(path, _MAX_PLAN_BYTES, "vehicle plan", InputError)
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
            if not data[key].strip():
                raise InputError(f"{path}: {key} is an empty path; give a file name ({key} = \"...\") or leave "
                                 f"the key out" + (" for no report" if key == "report" else ""))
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
_KIND_NAMES: dict[tuple[type, ...], str] = {_NUMBER: "a number", (int,): "a whole number", (bool,): "true or false",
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
                 model: str = "auto") -> tuple[Site | None, list[str]]:
    """The site for the field model: the options first, then the first recording with a GPS fix; no date means
    today (said in a note)."""
    fix = next((rec.gps for rec in recordings.values() if rec is not None and rec.gps is not None), None)
    position_from_log = fix is not None and (lat is None or lon is None)
    date_from_log = fix is not None and date is None and fix.date is not None
    lat, lon, alt_km, date, notes = site_from_gps(lat, lon, alt_km, date, fix)
    if lat is None or lon is None:
        return None, notes
    if date is None:
        date = _dt.datetime.now(_dt.timezone.utc).date().isoformat()
        notes.append(f"no date given: using today ({date}) for the field model")
    elif isinstance(date, _dt.date):
        date = date.isoformat()
    if model == "auto":   # the one rule of flight and heading (geomag.automatic_model)
        model, why = automatic_model(date)
        notes += [why] if why else []
    return Site(float(lat), float(lon), float(alt_km), date, model, position_from_log, date_from_log), notes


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
    bench: Bench | None = None
    prepared: dict[str, Prepared | None] = field(default_factory=dict)

    def text(self) -> str:
        r = self.result
        u = r.units
        lines = [f"compasscal vehicle: method {self.method}"]
        lines += ["  " + s for s in r.steps]
        lines.append(f"  result: total offset {fmt_vector(r.offset, r.offset_std)} {u}")
        if r.vehicle_hard_iron is not None and r.sensor_offset is not None:
            lines.append(f"          = sensor offset {fmt_vector(r.sensor_offset)} + vehicle hard iron "
                         f"{fmt_vector(r.vehicle_hard_iron)}")
        limit = self.calibration.quality.max_heading_error_deg
        lines += ["  " + s for s in prediction_lines(self.calibration.quality.prediction, limit)]
        for a in r.assumptions:
            lines.append(f"  assumes: {a}")
        if self.comparison:
            lines.append("  check against the full rotation (--reference):")
            for name, c in self.comparison.items():
                lines.append(f"    {name:<14} offset difference {fmt_vector(np.asarray(c['difference']))} {u} "
                             f"(|dz| = {abs(c['difference'][2]):.2f} = {c['z_difference_pct']:.2f}% of F; "
                             f"RMS {c['sigmas']:.1f} sigma over x, y, z)")
        alts = {k: v for k, v in self.alternatives.items() if k != self.method}
        if alts:
            lines.append("  other methods:")
            for name, alt in alts.items():
                if isinstance(alt, MethodResult):
                    lines.append(f"    {name:<14} offset {fmt_vector(alt.offset, alt.offset_std)}")
                else:
                    lines.append(f"    {name:<14} not possible: {alt}")
        for n in self.notes:
            lines.append(f"  note: {n}")
        for w in self.calibration.warnings:
            lines.append(f"  warning: {w}")
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------- run
def _default_method(preps: dict[str, Prepared | None], site: Site | None, heading_deg) -> str:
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


def run_method(name: str, preps: dict, bench: Bench | None, site: Site | None, *, heading_deg=None,
               heading_std_deg: float = DEFAULT_HEADING_STD_DEG, gain: float | None = None) -> MethodResult:
    if name in ("paper", "tilt-aware") and bench is None:
        raise InputError(f"method {name}: step 1 (--bench) is missing; the bench rotation gives the scale factors "
                         "(use --method turn-only or known-heading without it)")
    if name == "paper":
        assert bench is not None
        return paper(bench, preps.get("bench_level"), preps.get("turn"), preps.get("vehicle_level"),
                     None if site is None else wmm(site)["inclination_deg"])
    if name == "tilt-aware":
        assert bench is not None
        return tilt_aware(bench, preps.get("turn"), preps.get("vehicle_level"), preps.get("bench_level"))
    if name == "turn-only":
        return turn_only(preps.get("turn"), site, gain=gain)
    if name == "known-heading":
        return known_heading(preps.get("vehicle_level"), site, heading_deg, heading_std_deg=heading_std_deg,
                             bench=bench, gain=gain, turn=preps.get("turn"))
    raise InputError(f"unknown method {name!r}; use one of {', '.join(METHODS)}")


#: what to do when a method's fit is too uncertain, per method
_REMEDY = {
    "paper": "record longer, truly level poses and a slow full turn, or use --method tilt-aware",
    "tilt-aware": "record a slower turn with the accelerometer and more bench orientations",
    "turn-only": ("drive slow, complete circles on level ground away from steel and traffic (the field must not "
                  "change between circles), add --bench for tilt-aware, or give --gain"),
    "known-heading": ("give a more accurate --heading (GNSS or a surveyed line) and record the pose longer; the vehicle's "
                      "soft iron, where the turn shows it (its warning), needs --method tilt-aware or --reference"),
}


def judge(result: MethodResult, max_heading_error_deg: float = MAX_HEADING_ERROR_DEG) -> dict[str, Any]:
    """Refuse (FitRefused) a method result that is implausible or too uncertain; return its predicted heading error
    (``prediction.vehicle_prediction``).

    As ``calibrate`` (``pipeline.prediction``): the threshold judges the predicted part only, what the recordings
    measure; the assumed terms are stated apart and never judged. It applies to the level figure: a vehicle that
    cannot be tipped over operates near level (the 30-deg figure is reported, not judged). Implausible
    (``quality.judge_matrix``, the pipeline's own test): scales differing more than ``MAX_SCALE_RATIO`` (condition
    number of W), a non-positive determinant, or -- in physical units -- a field seen by the fit outside
    ``limits.EARTH_FIELD_UT``."""
    name = result.method
    problems, figures = _quality.judge_matrix(result.offset, result.matrix, result.field_strength, result.units,
                                              max_condition=MAX_SCALE_RATIO)
    if problems:
        why = problems[0]
        if why.startswith("the fitted matrix is near-singular"):
            why = (f"implausible fit: its scales differ {figures['condition_number']:.1f}x (more than "
                   f"{MAX_SCALE_RATIO:g}x is not soft iron)")
        raise FitRefused(f"method {name}: {why}; {_REMEDY[name]}")
    pred = vehicle_prediction(result)
    level = pred.get("level")
    if level is not None and (not np.isfinite(level) or level > max_heading_error_deg):
        raise FitRefused(f"method {name}: predicted 1-sigma heading error {level:.3g} deg (level) > "
                         f"--max-heading-error {max_heading_error_deg:g} deg (the part from the recordings; assumed "
                         f"terms are stated apart, not judged): the data determine the calibration too poorly; "
                         f"{_REMEDY[name]}, or raise --max-heading-error")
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


def _bench_advice(line: str) -> str:
    """calibrate's warning on the bench with its advice in vehicle's option: calibrate's fit with an accelerometer
    (--model auto or full-accel) is vehicle's --bench-model full or auto (full: the joint fit where it holds up)."""
    return line.replace("--model auto or full-accel", "--bench-model full or auto")


def run_vehicle(recordings: dict[str, Recording | None], *, method: str | None = None, lat: float | None = None,
                lon: float | None = None, alt_km: float | None = None, date: Any = None,
                heading_deg: float | None = None, heading_std_deg: float | None = None, gain: float | None = None,
                field_model: str = "auto", bench_model: str = "full", compare: bool = False,
                max_heading_error_deg: float | None = None) -> VehicleResult:
    """Run the vehicle procedure on recordings keyed bench, bench_level, turn, vehicle_level, reference.

    Every method's result is judged (``judge``): refused when implausible or when its predicted level heading error
    exceeds ``max_heading_error_deg`` (default ``compasscal.pipeline.MAX_HEADING_ERROR_DEG``)."""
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
    preps = {k: prepare(k, recordings.get(k)) for k in RECORDING_KEYS}
    units = {p.recording.units for k, p in preps.items() if p is not None}
    if len(units) > 1:
        raise InputError(f"the recordings are in different units ({', '.join(sorted(units))}); record them all the "
                         "same way or pass --units")
    site, notes = resolve_site(lat, lon, alt_km, date, recordings, field_model)
    notes[:0] = early_notes
    chosen = method or _default_method(preps, site, heading_deg)
    if method is None:
        notes.append(f"method {chosen} chosen ({'accelerometer data present' if chosen == 'tilt-aware' else 'default for the recordings given'})")
    bench = bench_step(preps["bench"], model=bench_model) if preps["bench"] is not None else None
    if bench is not None and chosen != "turn-only":   # calibrate's warnings on it: a mirror fitted as a 180-deg
        # mount, where no site refuses it (turn-only does not use the bench: nothing of it to say)
        notes += [f"{STEP_NAMES['bench']}: {_bench_advice(w)}" for w in bench.run.calibration.warnings]
    kw: dict[str, Any] = dict(heading_deg=heading_deg, heading_std_deg=heading_std_deg, gain=gain)
    result = run_method(chosen, preps, bench, site, **kw)
    # every method, known-heading too: a turn given with it is the mounted compass's as well, and a mirror turns it
    # the wrong way round whichever step the calibration came from (before the judgement: known-heading counts the
    # turn's soft iron, which a mirrored turn shows as a large one)
    notes += check_turn_handedness(preps["turn"], result)
    judge(result, max_heading_error_deg)
    inclination_deg = None if site is None else wmm(site)["inclination_deg"]
    notes += check_dip_sign(preps, result, inclination_deg, bench)
    if site is None:   # no dip sign to check: a known heading of the pose tells a negated field where the dip allows
        notes += check_reference_heading(preps["vehicle_level"], result, heading_deg)
    # the bench against the mounted recordings: their z column logged negated turns alike and dips right at level
    # (the dip check above refuses one mounted recording negated against the other, and names its dip)
    notes += check_mounted_z_sign(preps, bench, result, inclination_deg)
    alternatives: dict[str, MethodResult | str] = {chosen: result}
    if compare:
        for name in METHODS:
            if name == chosen:
                continue
            try:
                tried = run_method(name, preps, bench, site, **kw)
                alternatives[name] = tried
                judge(tried, max_heading_error_deg)
            except CompassCalError as err:
                alternatives[name] = str(err)
    reference = None
    comparison: dict[str, dict] = {}
    if preps["reference"] is not None:
        try:
            reference = run_joint_or_full(preps["reference"].recording).calibration
        except CompassCalError as err:
            raise type(err)(f"{STEP_NAMES['reference']}: the full rotation of the mounted compass could not be "
                            f"calibrated: {err}") from None
        for name, alt in alternatives.items():
            if isinstance(alt, MethodResult):
                comparison[name] = compare_to_reference(alt, reference)
        mine = comparison.get(chosen)
        if mine is not None and mine["sigmas"] > REFERENCE_MAX_SIGMA:
            raise FitRefused(f"method {chosen}: its offset differs from the full rotation (--reference) by "
                             f"{fmt_vector(np.asarray(mine['difference']))}, {mine['sigmas']:.1f} sigma (RMS over "
                             f"x, y, z; at most {REFERENCE_MAX_SIGMA:g} accepted): a step is wrong (known heading, "
                             "mounting, a moved compass) -- or calibrate the reference recording itself")
    cal = _calibration(result, alternatives, comparison, notes, bench, site, max_heading_error_deg)
    return VehicleResult(calibration=cal, method=chosen, result=result, alternatives=alternatives,
                         reference=reference, comparison=comparison, notes=notes, bench=bench, prepared=preps)


def _calibration(result: MethodResult, alternatives: dict, comparison: dict, notes: list[str],
                 bench: Bench | None, site: Site | None, max_heading_error_deg: float) -> Calibration:
    q: dict[str, Any] = {"vehicle_method": result.method, "steps": list(result.steps),
                         "assumptions": list(result.assumptions), "offset_std": result.offset_std}
    if result.sensor_offset is not None:
        q["sensor_offset"] = result.sensor_offset
        q["vehicle_hard_iron"] = result.vehicle_hard_iron
    q.update({f"method_{k}": v for k, v in result.quality.items()})
    q["predicted_heading_error_deg"] = vehicle_prediction(result)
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
    q["max_heading_error_deg"] = max_heading_error_deg
    return result.calibration(quality=q, warnings=list(result.warnings), metadata=meta)
