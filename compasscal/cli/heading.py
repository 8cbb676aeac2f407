"""``compasscal heading``: per-sample tilt-compensated magnetic and true heading of a recording."""

from __future__ import annotations

import argparse
import json
import warnings

import numpy as np

from ..core.atomic import STDOUT_SHOWN, is_stdout
from ..core.errors import InputError
from .common import (add_input_options, adopt_calibration_units, check_location, check_number, check_outputs,
                     is_copied, require_same_axes, summary_stream)
from .fitted_input import load_fitted_input
from .parser import COMMANDS
from ..heading.tilt_source import TILT_CHOICES


def parse_date(text: str | None):
    """``YYYY-MM-DD`` or a decimal year like ``2025.5`` -> decimal year; None stays None."""
    if text is None:
        return None
    from ..geomag import decimal_year

    try:
        return decimal_year(text)
    except InputError as err:
        raise InputError(f"--date: {err}") from None


def register(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "heading", help=COMMANDS["heading"],
        description="Apply a calibration to a recording and compute per-sample magnetic heading (tilt from the "
                    "log's attitude, else the accelerometer, level if there is none: see --tilt) and, with location "
                    "and date (options or the log's GPS), true heading from the geomagnetic model; flag disturbed and unreliable samples.")
    parser.add_argument("recording", help="recording (CSV or log); '-' reads a CSV from standard input")
    parser.add_argument("--cal", required=True, metavar="CAL.json", help="calibration file (compasscal/1)")
    parser.add_argument("--lat", type=float, default=None, help="latitude, deg (default: from the log's GPS)")
    parser.add_argument("--lon", type=float, default=None, help="longitude, deg east (default: from the log's GPS)")
    parser.add_argument("--alt-km", type=float, default=None,
                        help="height above the WGS84 ellipsoid, km (default: GPS, else 0)")
    parser.add_argument("--date", default=None, help="YYYY-MM-DD or decimal year (default: the log's GPS time)")
    parser.add_argument("--model", default="auto", choices=("auto", "wmm2025", "wmmhr2025", "igrf14"),
                        help="geomagnetic model (default auto, as flight: WMM2025 in its window 2025-2030, else "
                             "IGRF-14, 1900-2030, stated in the notes)")
    parser.add_argument("--tilt", default="auto", choices=TILT_CHOICES,
                        help="pitch/roll from the log's attitude (attitude: the default for a log with one; in "
                             "flight the accelerometer does not measure tilt), per sample from the accelerometer "
                             "(accel: the default otherwise), one mean level frame from its quasi-static samples "
                             "(mean: the default for a calibration whose fit found per-sample tilt unreliable, "
                             "a ground vehicle's), or level; auto picks as said")
    parser.add_argument("--allow-extrapolation", action="store_true",
                        help="evaluate the model outside its validity window (with a warning)")
    parser.add_argument("--field-tolerance-pct", type=float, default=None, metavar="PCT",
                        help="flag samples whose |field| differs from the expected one by more (default: 5)")
    parser.add_argument("--dip-tolerance-deg", type=float, default=None, metavar="DEG",
                        help="flag samples whose dip differs from the expected one by more (default: 5)")
    parser.add_argument("--signal-as-zero", action="store_true",
                        help="a calibration with a current (or throttle) term applies it at the log's current, read "
                             "as flight reads it; for a recording without that signal, apply the term at zero "
                             "(the heading then keeps that interference: said in the output)")
    parser.add_argument("-o", "--output", default=None, metavar="HEADING.csv",
                        help="per-sample table to write ('-': standard output, the summary then on standard "
                             "error); without it only the summary is printed")
    parser.add_argument("--json", action="store_true",
                        help="print the summary as one JSON document on standard output (messages go to standard "
                             "error)")
    parser.add_argument("--report", default=None, metavar="DIR",
                        help="write an HTML heading report with figures into DIR")
    add_input_options(parser)
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from ..data.calibration import Calibration
    from ..data.provenance import EXTRACTED_LOG
    from ..heading.signal import heading_signal
    from ..heading.table import DIP_TOLERANCE_DEG, FIELD_TOLERANCE_PCT, compute_heading
    from ..io import write_table

    if (args.lat is None) != (args.lon is None):
        raise InputError("give both --lat and --lon (or neither, to use the log's GPS)")
    check_location(args.lat, args.lon, args.alt_km)
    check_number("--field-tolerance-pct", args.field_tolerance_pct, 1e-6, 1e3, "%")
    check_number("--dip-tolerance-deg", args.dip_tolerance_deg, 1e-6, 90.0, "deg")
    to_stdout = is_stdout(args.output)
    if to_stdout and args.json:
        raise InputError("-o - and --json both write standard output: give the table a file name, or drop one")
    check_outputs(files=[args.output], dirs=[args.report], inputs=[args.cal, args.recording], stdout_ok=True)
    calibration = Calibration.load(args.cal)
    fitted = load_fitted_input(args, args.recording, calibration)
    recording = adopt_calibration_units(fitted.recording, calibration.units)
    # after load_input, which maps a bag's FLU axes by default
    require_same_axes(calibration, args, recording.metadata.get("format") or "csv",
                      recording.metadata.get(EXTRACTED_LOG),
                      accel_tilts=recording.accel_mps2 is not None and args.tilt != "level")
    attitude = logged_attitude(fitted, recording, calibration, args.tilt)
    signal = heading_signal(fitted.signal_source, recording, calibration, as_zero=args.signal_as_zero)
    table = compute_heading(
        recording, calibration, lat_deg=args.lat, lon_deg=args.lon, alt_km=args.alt_km, date=parse_date(args.date),
        model=args.model, allow_extrapolation=args.allow_extrapolation, tilt=args.tilt,
        field_tolerance_pct=FIELD_TOLERANCE_PCT if args.field_tolerance_pct is None else args.field_tolerance_pct,
        dip_tolerance_deg=DIP_TOLERANCE_DEG if args.dip_tolerance_deg is None else args.dip_tolerance_deg,
        signal=signal, attitude_down=attitude)
    # the report (which can still fail) before the table, the table last: no failure after a file is delivered
    lines = table.summary_lines()
    page = None
    if args.report:
        from ..report import write_heading_report  # matplotlib: loaded only when needed
        page = write_heading_report(table, recording, calibration, args.report, calibration_path=args.cal)
    if args.output:
        write_table(args.output, table.columns())
    # -q: nothing but errors when a table, report or document was asked for; the summary alone is still printed
    out = summary_stream(args, stdout_taken=args.json or to_stdout,
                         delivered=bool(args.output or args.report or args.json))
    if not args.json:
        for line in lines:
            print(line, file=out)
    if args.output:
        print(f"wrote {STDOUT_SHOWN if to_stdout else args.output}", file=out)
    if page:
        print(f"report written to {page}", file=out)
    if args.json:
        print(json.dumps(summary_document(table, args.output, page), indent=2, allow_nan=False))
    return 0


def logged_attitude(fitted, recording, calibration, tilt: str):
    """The body's "down" per sample from the log's attitude (None for a CSV, a log without one, or a tilt that
    does not use it: --tilt mean/level). The attitude is in body axes: a stream in a sensor's own axes (PX4's raw
    sensor_mag) takes it only where the calibration maps into the attitude's axes (a PX4 flight fit's)."""
    from ..data.provenance import read_provenance
    from ..heading.tilt_source import attitude_down, log_times_s

    if tilt in ("mean", "level"):
        return None
    att = fitted.log.attitude if fitted.log is not None else csv_attitude(fitted.path)
    times = log_times_s(recording)
    if att is None or att.t_s.size < 2 or times is None:
        return None
    flight_fit = isinstance((calibration.metadata or {}).get("flight"), dict)   # flight read them as FRD->NED
    if fitted.log is None and tilt in ("auto", "accel") and recording.accel_mps2 is not None and not flight_fit:
        # a table's quaternion columns name no frame (FLU->ENU and FRD->NED both write qw..qz): read as FRD->NED with
        # an accelerometer at hand, a ROS-convention table flipped every pitch (reviewer rev4: 37.9 deg RMS against
        # the accelerometer's 25.6), so only asked for, or where nothing else gives the tilt; nor is it --tilt accel's
        # yardstick (finalB: 100 % flagged, 143 deg stated); a flight fit of the table read them as FRD->NED: taken
        warnings.warn("the table's attitude columns are not used for the tilt (their frame is not recorded; the "
                      "accelerometer's tilt is applied): pass --tilt attitude if they are body FRD to NED",
                      stacklevel=2)
        return None
    body = (recording.metadata or {}).get("axes", "frd") == "frd"
    if not body and (read_provenance(calibration.metadata) or {}).get("rotation_frame") != "attitude":
        return None
    return attitude_down(att, times)


def csv_attitude(path: str):
    """A CSV's attitude columns (qw..qz or roll, pitch, yaw, as ``flight`` reads them), None without them (or for
    standard input, a pipe or a device: read once already, gone)."""
    from ..core.errors import CompassCalError
    from ..io import read_log

    if is_copied(path):
        return None
    try:
        return read_log(path).attitude
    except CompassCalError:   # a table that is no flight log: no attitude, the accelerometer's tilt
        return None


def summary_document(table, output, page) -> dict:
    """What ``heading --json`` prints: the figures of ``HeadingTable.summary_lines`` (NaN -> null)."""
    from ..data.calibration import jsonable

    return jsonable({
        "samples": len(table), "model": table.model, "declination_deg": table.declination_deg,
        "declination_uncertainty_deg": table.declination_uncertainty_deg, "inclination_deg": table.inclination_deg,
        "calibration_heading_error_deg": table.calibration_heading_error_deg,
        "heading_true_uncertainty_deg": table.heading_true_uncertainty_summary_deg,
        "expected_field": table.expected_field, "field_units": table.field_units,
        "expected_field_source": table.expected_field_source,
        "median_field_ratio": float(np.nanmedian(table.field_ratio)) if len(table) else None,
        "reference_dip_deg": table.reference_dip_deg, "reference_dip_source": table.reference_dip_source,
        "median_dip_error_deg": (float(np.nanmedian(table.dip_error_deg))
                                 if len(table) and np.any(np.isfinite(table.dip_error_deg)) else None),
        "disturbed_samples": int(np.sum(table.disturbed)), "disturbed_fraction": table.disturbed_fraction,
        "unreliable_samples": int(np.sum(table.unreliable)), "unreliable_fraction": table.unreliable_fraction,
        "level_assumed": table.level_assumed, "tilt": table.tilt,
        "tilt_heading_error_deg": table.tilt_heading_error_deg, "thresholds": dict(table.thresholds),
        "notes": list(table.notes), "warnings": list(table.warnings), "output": output,
        "report": None if page is None else str(page)})
