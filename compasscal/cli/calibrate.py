"""``compasscal calibrate``: fit a calibration to a recording and write the calibration file."""

from __future__ import annotations

import argparse
from dataclasses import replace
from importlib import resources

from ..calibrate import MAX_HEADING_ERROR_DEG, MODELS, run_calibration
from ..errors import InputError
from ..summary import format_calibration
from .common import Progress, add_input_options, check_number, check_outputs, input_axes, load_input

EXAMPLE = "ckexplorer_acc_mag_log.csv"


def example_path() -> str:
    """Path of the bundled real recording (Apache-2.0, CK-Explorer; see compasscal/examples/ATTRIBUTION.md)."""
    return str(resources.files("compasscal.examples") / EXAMPLE)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="fit a calibration to a recording",
                       description="Fit hard iron, soft iron, scale and (with an accelerometer) the mag-to-body "
                                   "rotation; refuse what the data do not support.")
    p.add_argument("input", nargs="?", help="recording: CSV, PX4 ULog, ArduPilot DataFlash .bin or ROS 2 bag")
    p.add_argument("--example", action="store_true",
                   help=f"calibrate the bundled real recording ({EXAMPLE}) and write a report")
    p.add_argument("-o", "--output", help="calibration file to write (JSON, format compasscal/1)")
    p.add_argument("--model", default="auto", choices=MODELS, help="error model (default: auto)")
    p.add_argument("--no-accel", action="store_true",
                   help="ignore the accelerometer (magnetometer-only fit; the rotation to the body stays unknown)")
    p.add_argument("--field-strength", type=float, help="expected |field| in the input's units (default: fitted)")
    p.add_argument("--max-heading-error", type=float, default=MAX_HEADING_ERROR_DEG,
                   help="refuse a fit whose predicted heading error exceeds this (deg, default %(default)s)")
    p.add_argument("--report", metavar="DIR", help="write an HTML report with figures into DIR")
    p.add_argument("--no-report", action="store_true", help="with --example: do not write the report")
    add_input_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.example == bool(args.input):
        raise InputError("give a recording to calibrate, or --example for the bundled one")
    path = example_path() if args.example else args.input
    report_dir = args.report or ("compasscal-report" if args.example and not args.no_report else None)
    check_number("--field-strength", args.field_strength, 1e-12, unit="(input units)")
    check_number("--max-heading-error", args.max_heading_error, 1e-6, 180.0, "deg")
    check_outputs(files=[args.output], dirs=[report_dir], inputs=[path])
    rec = load_input(args, path)
    result = run_calibration(rec, model=args.model, field_strength=args.field_strength,
                             use_accel=not args.no_accel, max_heading_error_deg=args.max_heading_error,
                             progress=Progress("fitting"))
    from ..report import format_report_metrics, report_metrics  # matplotlib: loaded only when needed

    cal = replace(result.calibration, metadata={**result.calibration.metadata, "input_axes": input_axes(args)})
    # everything that can fail comes before the calibration file, which is written last: a file delivered is
    # never followed by a failure (and a closed pipe on stdout must not cost the user the calibration)
    text = "\n".join([f"{path}: {len(rec)} samples read", format_calibration(cal),
                      format_report_metrics(report_metrics(result))])
    page = None
    if report_dir:
        from ..report import write_calibration_report
        page = write_calibration_report(result, report_dir)
    if args.output:
        cal.save(args.output)
    print(text)
    if args.output:
        print(f"calibration written to {args.output}")
    if page:
        print(f"report written to {page}")
    return 0
