"""``compasscal vehicle``: calibrate a compass on a vehicle that cannot be tipped over (the paper's sec. 4.2).

    compasscal vehicle --bench b.csv --bench-level l1.csv --turn t.csv --vehicle-level l2.csv -o cal.json
    compasscal vehicle plan.toml -o cal.json            # the same recordings named in a TOML plan
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

from ..core.errors import FitRefused, InputError
from ..data.recording import Recording
from ..pipeline import MAX_HEADING_ERROR_DEG
from ..core.units import normalise_unit
from ..vehicle.turn_only import GAIN_MISMATCH_REFUSE, GAIN_MISMATCH_WARN
from ..vehicle.workflow import DEFAULT_HEADING_STD_DEG
from .common import (add_input_options, check_outputs, load_input, record_input, refuse_unread_options,
                     summary_stream)
from .parser import COMMANDS

DESCRIPTION = """\
The paper's procedure for vehicles too large to stand on end, as four recordings:
  1. --bench          the compass module off the vehicle, rotated through all orientations (scale factors, the
                      sensor's own offset and, with an accelerometer, the dip angle);
  2. --bench-level    off the vehicle, level (Z reading Hz1);
  3. --turn           mounted, the vehicle turned through >= 360 deg of heading on the ground (X, Y hard iron);
  4. --vehicle-level  mounted, level (Hz2; vehicle Z hard iron = Hz2 - Hz1 with additive offsets).
The calibration file holds the total offset = sensor offset + vehicle hard iron.

Methods (--method): paper (the four steps); tilt-aware (default with accelerometer data: every turn and level
sample, |b| = F and b.g = F sin(dip) with the bench's W and dip); turn-only (no bench: the turn, the accelerometer
and the WMM at --lat/--lon/--date; the z scale is assumed equal to the horizontal scale unless --gain is given);
known-heading (the vehicle-level pose at a known true --heading: offset = m - W^-1 b_WMM, like ArduPilot's
large-vehicle calibration; it cannot see soft iron). --reference (a full rotation of the mounted compass, if
ever possible) checks the result. A TOML plan may name every recording and option (keys: bench, bench_level, turn,
vehicle_level, reference, method, lat, lon, alt_km, date, heading_deg, heading_std_deg, gain, max_heading_error,
units, ...);
relative paths are resolved against the plan's folder; command-line options override it. Every method refuses
(exit 3, no file written) an implausible fit or one whose predicted level heading error exceeds
--max-heading-error."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("vehicle", help=COMMANDS["vehicle"],
                       description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("plan", nargs="?", help="TOML plan naming the recordings (optional)")
    g = p.add_argument_group("recordings")
    g.add_argument("--bench", help="step 1: module off the vehicle, rotated through all orientations")
    g.add_argument("--bench-level", help="step 2: module off the vehicle, level")
    g.add_argument("--turn", help="step 3: mounted, vehicle turned through >= 360 deg on the ground")
    g.add_argument("--vehicle-level", help="step 4: mounted, vehicle level (at --heading for known-heading)")
    g.add_argument("--reference", help="a full-sphere rotation of the mounted compass, to check the result")
    m = p.add_argument_group("method")
    m.add_argument("--method", choices=("paper", "tilt-aware", "turn-only", "known-heading"),
                   help="default: tilt-aware with accelerometer data, else paper")
    m.add_argument("--compare", action="store_true", help="also run every other method the recordings allow")
    m.add_argument("--bench-model", default=None, choices=("full", "axis", "auto"),
                   help="model of the bench fit (default full: all of W and the sensor offset)")
    m.add_argument("--lat", type=float, help="latitude, deg (field model; default: the log's GPS)")
    m.add_argument("--lon", type=float, help="longitude, deg")
    m.add_argument("--alt-km", type=float, help="height above the WGS84 ellipsoid, km (default 0)")
    m.add_argument("--date", help="date YYYY-MM-DD or decimal year (default: the log's GPS time, else today)")
    m.add_argument("--field-model", default=None, choices=("auto", "wmm2025", "wmmhr2025", "igrf14"),
                   help="geomagnetic model (default auto, as flight and heading: WMM2025 in 2025-2030, else IGRF-14)")
    m.add_argument("--heading", dest="heading_deg", type=float,
                   help="known-heading: true heading of the vehicle-level pose, deg clockwise from true north "
                        "(0..360; -180..0 is wrapped with a note)")
    m.add_argument("--gain", type=float, help="raw units per uT (counts per uT): the z gain for turn-only instead "
                                              "of the isotropy assumption (refused, exit 3, when more than "
                                              f"~{100 * GAIN_MISMATCH_REFUSE:.0f}%% off the turn's horizontal scale; "
                                              f"warned beyond {100 * GAIN_MISMATCH_WARN:.0f}%%); the scale for "
                                              "known-heading without bench")
    m.add_argument("--heading-std", dest="heading_std_deg", type=float,
                   help=f"its 1-sigma uncertainty, deg, > 0 (default {DEFAULT_HEADING_STD_DEG:g})")
    m.add_argument("--max-heading-error", dest="max_heading_error", type=float, default=None,
                   help="refuse (exit 3, no file) when the predicted 1-sigma heading error, level, exceeds this (deg; "
                        f"default {MAX_HEADING_ERROR_DEG:g})")
    add_input_options(p)
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", help="calibration file to write (compasscal/1 JSON)")
    o.add_argument("--report", metavar="DIR", help="write an HTML report into DIR")
    o.add_argument("--json", action="store_true", help="print the result as JSON instead of text")
    p.set_defaults(func=run)


#: the recording whose provenance the calibration records: the first given, mounted ones first
_PROVENANCE_ORDER = ("turn", "vehicle_level", "reference", "bench", "bench_level")

_DEFAULTS = {"accel_units": "auto", "gyro_units": "rad/s"}


def _merge(args: argparse.Namespace, plan: dict) -> argparse.Namespace:
    """Command-line values win; the plan fills what the command line left unset."""
    merged = argparse.Namespace(**vars(args))
    mapping = {"axes": "mag_axes"}
    for key, value in plan.items():
        attr = mapping.get(key, key)
        current = getattr(merged, attr, None)
        if current is None or (attr in _DEFAULTS and current == _DEFAULTS[attr]):
            setattr(merged, attr, value)
    if merged.units is not None:
        merged.units = normalise_unit(merged.units)
    return merged


def _write_refusal(recordings: dict[str, Recording | None], reason: str, directory: str) -> str:
    """calibrate's refusal page (report.refusal_report), of the recording of the step the refusal names (the
    steps' labels, vehicle.steps.STEP_NAMES, open their messages), else of the turn, with the vehicle's
    next steps: a vehicle turn is no whole-sphere rotation, so calibrate's "hold it in the missing attitudes" is
    not the advice."""
    from ..report.page import esc
    from ..report.refusal_report import write_refusal_report
    from ..vehicle.steps import STEP_NAMES

    given = {k: r for k, r in recordings.items() if r is not None}
    # no step named (a method's own refusal, e.g. its predicted heading error): the turn, which every method fits
    key = next((k for k in given if STEP_NAMES.get(k, k) in reason), "turn" if "turn" in given else next(iter(given)))
    label = STEP_NAMES.get(key, key)
    steps = [f"The reason above names what to record again; this page shows {esc(label)} as recorded.",
             "Then: <code>compasscal vehicle ... --report DIR</code>; what each step and method needs: "
             "<code>compasscal vehicle --help</code>."]
    return str(write_refusal_report(given[key], reason, directory, title=f"Vehicle calibration refused ({label})",
                                    next_steps=steps))


def run(args: argparse.Namespace) -> int:
    from ..report.vehicle_report import write_vehicle_report
    from ..vehicle.workflow import RECORDING_KEYS, load_plan, run_vehicle

    plan = load_plan(args.plan) if args.plan else {}
    a = _merge(args, plan)
    check_outputs(files=[a.output], dirs=[a.report],
                  inputs=[args.plan] + [getattr(a, key, None) for key in RECORDING_KEYS])
    recordings: dict[str, Recording | None] = {}
    for key in RECORDING_KEYS:
        path = getattr(a, key, None)
        if path:
            recordings[key] = load_input(a, str(path), alone=False)
    # on all recordings: a CSV bench's --accel-units is that CSV's, not an error for the ULog turn beside it
    refuse_unread_options(a, [r for r in recordings.values() if r is not None])
    if not recordings:
        raise InputError("no recordings given: name them with --bench, --bench-level, --turn, --vehicle-level (or "
                         "in a TOML plan); see 'compasscal vehicle --help'")
    try:
        vr = run_vehicle(recordings, method=a.method, lat=a.lat, lon=a.lon, alt_km=a.alt_km, date=a.date,
                         heading_deg=a.heading_deg, heading_std_deg=a.heading_std_deg, gain=a.gain,
                         field_model=a.field_model or "auto", bench_model=a.bench_model or "full",
                         compare=bool(a.compare), max_heading_error_deg=a.max_heading_error)
    except FitRefused as why:
        if not a.report:
            raise
        # the refusal gets its page, as calibrate's and flight's do; still exit 3
        refusal_page = _write_refusal(recordings, str(why), a.report)
        raise FitRefused(f"{why} (refusal report: {refusal_page})") from None
    # the mapping and provenance as calibrate records them, of the mounted compass's readings: the firmware that
    # applies the calibration (its onboard parameters, the instance export writes) is the vehicle's
    read = {k: r for k, r in recordings.items() if r is not None}
    key = next((k for k in _PROVENANCE_ORDER if k in read), next(iter(read)))
    vr = replace(vr, calibration=record_input(vr.calibration, read[key], a, str(getattr(a, key))))
    if args.json:
        out = vr.calibration.to_dict()
        out.pop("covariance", None)
        text = json.dumps(out, indent=2, allow_nan=False)
    else:
        text = vr.text()
    page = write_vehicle_report(vr, a.report, calibration_path=a.output, max_heading_error_deg=a.max_heading_error) \
        if a.report else None  # before the file: see calibrate
    if a.output:
        vr.calibration.save(a.output)
    if args.json:
        print(text)
        return 0
    talk = summary_stream(args, delivered=bool(a.output or page))  # -q: nothing but errors when a file was asked for
    print(text, file=talk)
    if a.output:
        print(f"calibration -> {a.output}", file=talk)
    if page is not None:
        print(f"report -> {page}", file=talk)
    return 0
