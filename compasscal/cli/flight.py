"""``compasscal flight``: calibrate compasses from an ordinary flight log (logged attitude + geomagnetic model)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TextIO

from ..data.calibration import jsonable
from ..core.errors import CompassCalError, InputError
from ..flight import run_flight
from ..flight.workflow import flight_prediction
from ..flight.lag import lag_summary
from ..flight.linear import STRUCTURES
from ..flight.still import STILL_VERDICT, StillFit
from ..core.limits import MAX_HEADING_ERROR_DEG
from ..core.units import FIELD_UNITS_UT, convert_field, unit_to_ut
from .common import check_outputs, summary_stream
from .heading import parse_date
from .parser import COMMANDS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("flight", help=COMMANDS["flight"],
                       description="Fit raw = D b + o + c s to a flight log: the geomagnetic model's field rotated "
                                   "into the body by the logged attitude, s the battery current (or throttle). "
                                   "Nested models are chosen on held-back time blocks.")
    p.add_argument("log", help="ArduPilot .bin, PX4 .ulg, MAVLink .tlog or CSV (t, mx.., qw.. or roll.., lat, "
                               "lon, alt_m, current_a, throttle)")
    p.add_argument("-o", "--output", required=True,
                   help="calibration file to write; with --instance all a directory (instance<N>.json, N the log's "
                        "0-based compass instance)")
    p.add_argument("--instance", default="0", help="compass instance (0-based) or 'all' (default 0)")
    p.add_argument("--signal", default="auto", choices=("auto", "current", "throttle", "none"),
                   help="interference signal (default: current if logged, else throttle)")
    p.add_argument("--interference", default="auto", choices=("auto", "yes", "no"),
                   help="fit the interference term: chosen on held-back blocks (auto), required (yes), or not")
    p.add_argument("--model", default="auto", choices=("auto",) + STRUCTURES,
                   help="calibration model (default: chosen on held-back time blocks)")
    p.add_argument("--field-model", default="auto", choices=("auto", "wmm2025", "wmmhr2025", "igrf14"),
                   help="geomagnetic model (default: WMM2025 in 2025-2030, else IGRF-14)")
    p.add_argument("--date", default=None, help="YYYY-MM-DD or decimal year when the log has no GPS time")
    p.add_argument("--lat", type=float, default=None, help="latitude, deg, when the log has no position")
    p.add_argument("--lon", type=float, default=None, help="longitude, deg east, when the log has no position")
    p.add_argument("--alt-km", type=float, default=0.0, help="height above the ellipsoid, km (with --lat/--lon)")
    p.add_argument("--start", type=float, default=None, help="use the log from this many seconds")
    p.add_argument("--end", type=float, default=None, help="use the log up to this many seconds")
    p.add_argument("--lag", type=float, default=None,
                   help="magnetometer-to-attitude lag, s, > 0 when the magnetometer is late, within +-1 "
                        "(default: estimated)")
    p.add_argument("--max-heading-error", type=float, default=MAX_HEADING_ERROR_DEG,
                   help="refuse a compass whose predicted heading error exceeds this (deg, default %(default)s, as "
                        "calibrate): exit 3")
    p.add_argument("--report", default=None, metavar="DIR", help="write an HTML report with figures into DIR")
    p.add_argument("--units", default=None,
                   help="magnetometer unit, replacing the one the log records (default: a log's own; a CSV's from "
                        "its header, else uT); a physical unit (uT, nT, T, gauss, mgauss): the fit compares the "
                        "readings with the field model's, which raw counts have no size to compare with")
    p.add_argument("--json", action="store_true",
                   help="print one JSON document on standard output: the calibration (compasscal/1), or with "
                        "--instance all {compasses: {N: calibration}, refused: {N: reason}, trusted: N}; the "
                        "summary and messages go to standard error")
    p.set_defaults(func=run)


def _print_result(result, out: TextIO) -> None:
    for inst, r in sorted(result.compasses.items()):
        f = r.fit
        mg = convert_field(1.0, f.units, "mgauss")
        term = ""
        if f.with_signal:
            term = f", {f.signal_name} term {convert_field(f.coefficients, f.units, 'mgauss').round(3).tolist()} " \
                   f"mGauss per {'A' if f.signal_name == 'current' else 'unit throttle'}"
        print(f"compass {inst}: model {f.structure}{' + interference' if f.with_signal else ''}{term}; held-back "
              f"residual {f.heldout_rms * mg:.1f} mGauss, predicted heading error {f.predicted_heading_error_deg:.2f} "
              f"deg, lag {lag_summary(f.lag)}, attitude "
              f"coverage {f.coverage:.0%}, mounting rotation "
              + ("not checked (the vehicle did not turn)" if isinstance(f, StillFit) else f"{f.rotation_deg:.1f} deg"),
              file=out)
        print("  models (held-back residual before modelling the logged yaw's wander, mGauss): " + ", ".join(
            (f"{sc.name} {sc.heldout_rms * mg:.1f}" + (" (the firmware cannot take it)" if sc.firmware else ""))
            if sc.determined else f"{sc.name} undetermined" for sc in f.scores), file=out)
        if isinstance(f, StillFit):
            print(f"  {STILL_VERDICT}; assumed, not predicted (what each moves the offsets by; the largest heading "
                  "error it costs once the vehicle turns): " + "; ".join(
                      f"{t['term']}: {t['offset_error_mgauss']:.1f} mGauss, {t['heading_deg']:.2f} deg"
                      for t in f.assumed["terms"]), file=out)
        else:   # the assumed term of a full fit, printed apart: not counted in the predicted figure
            assumed = flight_prediction(f)["assumed"]
            if assumed["into_heading"]:
                print(f"  assumed, not predicted: {assumed['term']}: a prior of {assumed['reference_yaw_prior_deg']:g} "
                      f"deg (1 sigma), not counted in the predicted {f.predicted_heading_error_deg:.2f} deg; to measure "
                      f"it: {assumed['how_to_measure']}", file=out)
            else:   # a model without a rotation: the logged yaw's mean error is no term of its heading
                print(f"  not assumed: {assumed['term']}", file=out)
        print(f"  new heading - logged yaw: median {r.heading_vs_logged_yaw_deg['median_deg']:.1f} deg", file=out)
        for note in f.notes:
            print(f"  note: {note}", file=out)
    for inst, why in sorted(result.refused.items()):
        print(f"compass {inst}: refused: {why}", file=out)
    for pair in result.inter_compass:
        a, b = pair["compasses"]
        print(f"compasses {a} and {b}: angle between their fields median {pair['median_deg']:.1f} deg (95 % "
              f"{pair['p95_deg']:.1f}) after calibration, {pair['median_before_deg']:.1f} deg raw (onboard "
              "calibration undone)", file=out)
        print(f"  {pair['consistency'].sentence(f'compasses {a} and {b}')}", file=out)
    if len(result.compasses) > 1:
        print(f"trust compass {result.trusted} (lowest held-back residual)", file=out)
    if any(inst > 0 for inst in result.compasses):
        print("numbering: compasses are numbered as the log numbers them, from 0 (ArduPilot: by priority); "
              "ArduPilot's parameters count from 1 and follow COMPASS_DEV_IDn (compass 1 here is COMPASS_OFS2_* "
              "unless COMPASS_PRIOn_ID reorder them), PX4 matches CAL_MAGn by device id; the calibration file "
              "records which, and export writes that slot by itself", file=out)
    yr = result.yaw_reference
    if yr.get("course_check") == "done":
        print(f"reference: logged yaw - GPS course in straight flight: median {yr['yaw_minus_course_median_deg']:.1f}"
              f" deg over {yr['straight_samples']} samples ({yr['caveat']})", file=out)
    print(f"reference: {yr['note']}", file=out)


def check_flight_outputs(args: argparse.Namespace, instance: str) -> None:
    """Every output checked before the log is read; with --instance all, -o is a folder, so a name that is an
    existing file or ends in .json (a folder called f.json is what the user did not want) is refused."""
    if instance != "all":
        check_outputs(files=[args.output], dirs=[args.report], inputs=[args.log])
        return
    out = Path(args.output)
    if out.suffix.lower() == ".json" or (out.exists() and not out.is_dir()):
        raise InputError(f"-o {args.output}: --instance all writes one file per compass (instance<N>.json) into a "
                         "folder: give a folder, e.g. -o cals/, or pick one compass with --instance N")
    check_outputs(dirs=[args.output, args.report])
    others = [p.name for p in _instance_files(out) if _fitted_to(p) != str(Path(args.log).resolve())]
    if others:   # they would sit beside this log's files looking like its compasses
        raise InputError(f"-o {args.output}: the folder holds {', '.join(others)} from another log (or not a flight "
                         "calibration): give an empty or new folder, or remove those files")


def _instance_files(folder: Path) -> list[Path]:
    return sorted(folder.glob("instance*.json")) if folder.is_dir() else []


def _fitted_to(path: Path) -> str | None:
    """The resolved path of the log a flight calibration file was fitted to (None: unreadable or not one)."""
    try:
        source = json.loads(path.read_text()).get("flight", {}).get("source")
    except (OSError, ValueError, AttributeError):
        return None
    return str(Path(source).resolve()) if isinstance(source, str) else None


#: glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def reuse_freed_memory() -> bool:
    """Ask glibc's allocator to keep freed memory for reuse within this one command. By default it gives blocks of a
    few MB back to the system and maps them afresh, so every temporary array of the fit (8.6 MB per 360,000 x 3 on
    a 1-hour 100 Hz log) pays its page faults again: ~100,000 faults and ~0.5 s of system time per 1-hour flight,
    ~55,000 and 0.1-0.3 s less CPU with this (issue 23), the peak memory the same. The threshold for mapping is
    raised first and the one for trimming only where that took (trimming alone would map every block afresh).
    Returns whether both took; elsewhere (not glibc) nothing changes."""
    try:
        import ctypes
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, 1 << 29)) and bool(mallopt(_M_TRIM_THRESHOLD, 1 << 30))


def run(args: argparse.Namespace) -> int:
    instance = args.instance.strip().lower()
    if instance != "all" and not instance.isdigit():
        raise InputError(f"--instance must be a number or 'all', not {args.instance!r}")
    if args.units is not None and unit_to_ut(args.units) is None:   # an unknown unit is refused by its name here
        raise InputError(f"--units {args.units}: flight fits the readings to the geomagnetic model's field, in a "
                         "physical unit; raw counts have no size in uT: give the unit the log's magnetometer is in "
                         f"({', '.join(u for u, size in FIELD_UNITS_UT.items() if size is not None)})")
    check_flight_outputs(args, instance)
    reuse_freed_memory()
    position = None
    if args.lat is not None or args.lon is not None:
        if args.lat is None or args.lon is None:
            raise InputError("give both --lat and --lon")
        position = (args.lat, args.lon, args.alt_km)
    try:
        result = run_flight(args.log, instances="all" if instance == "all" else int(instance),
                            signal=None if args.signal == "none" else args.signal, structure=args.model,
                            with_signal={"auto": None, "yes": True, "no": False}[args.interference],
                            date=parse_date(args.date), position=position, field_model=args.field_model,
                            start_s=args.start, end_s=args.end, lag_s=args.lag, units=args.units,
                            max_heading_error_deg=args.max_heading_error)
    except CompassCalError as err:
        if args.report:   # the refusal gets its page, as calibrate's does
            from ..report.flight_report import write_flight_refusal
            print(f"report -> {write_flight_refusal(args.log, str(err), args.report, refusal=err)}", file=sys.stderr)
        raise
    talk = summary_stream(args, stdout_taken=args.json)
    _print_result(result, talk)
    out = Path(args.output)
    paths = ({inst: str(out / f"instance{inst}.json") for inst in result.compasses} if instance == "all"
             else {int(instance): str(out)})
    page = None
    if args.report:   # before the files, as calibrate: a report that fails leaves no calibration behind
        from ..report.flight_report import write_flight_report  # matplotlib: loaded only when needed
        page = write_flight_report(result, args.report, calibration_paths=paths,
                                   max_heading_error_deg=getattr(args, "max_heading_error", None))
    if instance == "all":
        out.mkdir(parents=True, exist_ok=True)
        for inst, r in sorted(result.compasses.items()):
            r.calibration.save(paths[inst])
        # this log's files from an earlier run that this run did not write (a compass refused now): not left
        # looking current (check_flight_outputs refused the folder if it held another log's)
        stale = [p for p in _instance_files(out) if str(p) not in paths.values()]
        for p in stale:
            p.unlink()
        print(f"calibrations -> {out}/instance<N>.json (N: the log's 0-based compass instance; export finds the "
              "firmware's own slot from the file)" + (f"; removed {', '.join(p.name for p in stale)} of an earlier "
                                                      "run of this log" if stale else ""), file=talk)
    else:
        result.compasses[int(instance)].calibration.save(out)
        print(f"calibration -> {out}", file=talk)
    if page is not None:
        print(f"report -> {page}", file=talk)
    if args.json:  # after the files: a closed pipe must not cost the user the calibration
        if instance == "all":
            doc = {"compasses": {str(i): r.calibration.to_dict() for i, r in sorted(result.compasses.items())},
                   "refused": {str(i): why for i, why in sorted(result.refused.items())}, "trusted": result.trusted}
            sys.stdout.write(json.dumps(jsonable(doc), indent=2, allow_nan=False) + "\n")
        else:
            sys.stdout.write(result.compasses[int(instance)].calibration.to_json())
        sys.stdout.flush()
    return 0
