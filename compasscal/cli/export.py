"""``compasscal export``: a calibration file as ArduPilot/PX4 parameters, a C header or compasscal JSON."""

from __future__ import annotations

import argparse
import json
import sys

from ..core.atomic import STDOUT_SHOWN, is_stdout
from ..export import COUNTS_PER_GAUSS_RANGE, EXPORT_FORMATS
from ..core.limits import MAX_HEADING_ERROR_DEG
from ..export.form import ALLOW_RADIUS_FLAG
from ..export.rotation import ROTATION_MODES
from .common import check_outputs
from .parser import COMMANDS


def _instance(text: str) -> int | str:
    if text.strip().lower() == "all":
        return "all"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--instance takes a number or 'all', not {text!r}") from None


def register(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "export", help=COMMANDS["export"],
        description="Export a compasscal calibration: ardupilot (.param, COMPASS_OFS/DIA/ODI/SCALE in mGauss), "
                    "px4 (QGC .params, CAL_MAGn_*OFF/*SCALE/*ODIAG in gauss), c (C99 header with "
                    "<prefix>_apply()), json (compasscal/1), matlab (a .m script with A, b, expmfs as MATLAB's magcal "
                    "returns them: C = (D - b) * A on row vectors). Autopilots take a symmetric matrix and an orientation: "
                    "the rotation a calibration holds (frame accelerometer) is written as the nearest "
                    "COMPASS_ORIENTn / CAL_MAGn_ROT entry where that drops no more than --max-heading-error, else "
                    "exactly as custom angles where its log shows the firmware has them (--rotation); if what the file "
                    "cannot carry, with the calibration's own predicted heading error (in quadrature), exceeds "
                    "--max-heading-error, the export is refused (exit 3), as is a calibration whose own error "
                    "exceeds it with nothing dropped. "
                    "Parameters the autopilot itself would reject (ArduPilot: "
                    "diagonal outside 0.2..5, |off-diagonal| >= 1, offsets over COMPASS_OFFS_MAX, 1800 mGauss or --offsets-max; "
                    "PX4: a non-positive diagonal, or raw readings of radius outside 0.2..0.7 gauss, which its "
                    f"calibrator rejects, unless {ALLOW_RADIUS_FLAG}) are refused; ones it would flag (PX4: offsets over 1.3 gauss) and a matrix far from identity are "
                    "warned about.")
    parser.add_argument("calibration", metavar="CAL.json", nargs="+",
                        help="calibration file (compasscal/1); several with --instance all")
    parser.add_argument("--format", required=True, choices=EXPORT_FORMATS, dest="export_format")
    parser.add_argument("--instance", type=_instance, default=None, metavar="N|all",
                        help="which parameter slot (default: the compass the calibration was recorded from, when "
                             "it was fitted to a log of that autopilot: the file records its firmware, 0-based log "
                             "instance and device id), in the autopilot's own numbering, which differs per format; "
                             "'all': every calibration given, each at its recorded compass, into one file: "
                             "ardupilot is 1-based, 1..3 (default 1; e.g. --instance 2 writes COMPASS_OFS2_X, "
                             "COMPASS_DIA2_X, ...); px4 is 0-based, 0..3 (default 0; e.g. --instance 2 writes "
                             "CAL_MAG2_XOFF, ... and CAL_MAG2_ID when the device id is known); c, json and matlab "
                             "take no --instance. Log readers (calibrate / flight / extract --instance) are 0-based "
                             "and number ArduPilot's compasses as its MAG messages do, by priority (COMPASS_PRIOn_ID); "
                             "export --format ardupilot --instance N names the parameter slot COMPASS_OFSN..., the "
                             "compass with COMPASS_DEV_IDN: without reordered priorities flight --instance 1 is "
                             "export --instance 2, and export picks the right one by itself from the calibration "
                             "file")
    lo, hi = COUNTS_PER_GAUSS_RANGE
    parser.add_argument("--counts-per-gauss", type=float, default=None, metavar="X",
                        help=f"sensor scale (LSB per gauss, {lo:g}..{hi:g}) to export a calibration made in raw "
                             "counts; refused for a calibration already in a physical unit")
    parser.add_argument("--prefix", default="compasscal", metavar="NAME",
                        help="--format c only: C identifier prefix of the header's symbols (NAME_offset, "
                             "NAME_matrix, NAME_apply) and of its include guard NAME_CALIBRATION_H; give each "
                             "compass its own to include several headers in one file (default compasscal)")
    parser.add_argument("--rotation", choices=ROTATION_MODES, default="auto",
                        help="how ardupilot/px4 carry the calibration's mounting rotation: auto (default) the "
                             "nearest COMPASS_ORIENTn / CAL_MAGn_ROT entry where what it drops costs no more than "
                             "--max-heading-error, else custom angles where the calibration's log shows its firmware "
                             "has them and a custom slot is free (not used by AHRS_ORIENTATION or another compass); "
                             "enum the nearest entry; custom the exact roll/pitch/yaw in the form the log shows "
                             "(ArduPilot with CUST_ROT_ENABLE: COMPASS_ORIENTn=101/102 with CUST_ROT1/2_*, which "
                             "need CUST_ROT_ENABLE=1 and a reboot before they load; older ArduPilot "
                             "with COMPASS_CUS_ROLL, e.g. ArduPlane 4.2.3: COMPASS_ORIENTn=100 with "
                             "COMPASS_CUS_ROLL/PIT/YAW; PX4 1.15+: CAL_MAGn_ROT=100 with CAL_MAGn_ROLL/PITCH/YAW)")
    parser.add_argument("--max-heading-error", type=float, default=MAX_HEADING_ERROR_DEG, metavar="DEG",
                        help="refuse (exit 3) when what the firmware will apply errs more than this: the "
                             "calibration's own predicted heading error with what the file drops (a rotation or "
                             "off-diagonals it cannot carry) in quadrature, whether or not anything is dropped "
                             "(deg at level, default %(default)s: the one heading limit, the same calibrate and "
                             "flight refuse a calibration at; a calibration accepted at a higher limit needs it "
                             "here too)")
    parser.add_argument("--allow-rotation-loss", action="store_true",
                        help="write the file even where what it drops takes it over the limit, stating the cost in "
                             "it and on stderr (never a calibration whose own error is over the limit)")
    parser.add_argument(ALLOW_RADIUS_FLAG, action="store_true",
                        help="px4: write a calibration whose raw readings' radius (field / scale det^(1/3)) is "
                             "outside 0.2-0.7 gauss, which PX4's own calibrator rejects (mag_calibration.cpp "
                             "'sphere radius invalid') but its parameter loader takes (any positive scale): a "
                             "strong-field site or a high-gain sensor; the file says PX4 would have rejected it, "
                             "and why")
    parser.add_argument("--offsets-max", type=float, default=None, metavar="MGAUSS",
                        help="ardupilot: the vehicle's COMPASS_OFFS_MAX (500..3000 mGauss, default 1800) the "
                             "offsets are checked against")
    parser.add_argument("--sysid", type=int, default=1, metavar="N",
                        help="px4: QGroundControl vehicle id (MAV_SYS_ID; QGC rejects a file for another, default 1)")
    parser.add_argument("--compid", type=int, default=1, metavar="N", help="px4: component id (default 1)")
    parser.add_argument("-o", "--output", required=True, metavar="FILE",
                        help="file to write; '-' writes it to standard output")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON document on standard output: the parameters written (ardupilot, px4), "
                             "the orientation chosen and the warnings (needs -o FILE, not -o -)")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from ..data.calibration import Calibration
    from ..core.errors import ExportError
    from ..export import ExportOptions, check_instance, export_calibration, export_calibrations

    every = args.instance == "all"
    if len(args.calibration) > 1 and not every:
        raise ExportError("several calibration files go into one parameter file only with --instance all")
    if not every:
        check_instance(args.export_format, args.instance)  # before reading the file: a usage error is one line
    if args.offsets_max is not None and args.export_format != "ardupilot":
        raise ExportError("--offsets-max applies only to --format ardupilot (COMPASS_OFFS_MAX)")
    if (args.sysid, args.compid) != (1, 1) and args.export_format != "px4":
        raise ExportError("--sysid / --compid apply only to --format px4 (QGroundControl .params)")
    if args.allow_radius_out_of_range and args.export_format != "px4":
        raise ExportError(f"{ALLOW_RADIUS_FLAG} applies only to --format px4 (PX4's calibrator's sphere-radius "
                          "check)")
    options = ExportOptions(rotation=args.rotation, max_heading_error_deg=args.max_heading_error,
                            allow_rotation_loss=args.allow_rotation_loss, offsets_max_mgauss=args.offsets_max,
                            allow_radius_out_of_range=args.allow_radius_out_of_range,
                            sysid=args.sysid, compid=args.compid)
    if args.json and is_stdout(args.output):
        raise ExportError("--json prints its document on standard output; write the file with -o FILE")
    check_outputs(files=[args.output], inputs=list(args.calibration), stdout_ok=True)
    cals = [Calibration.load(path) for path in args.calibration]
    if every:
        notes = export_calibrations(cals, args.export_format, args.output, counts_per_gauss=args.counts_per_gauss,
                                    options=options)
    else:
        notes = export_calibration(cals[0], args.export_format, args.output, instance=args.instance,
                                   counts_per_gauss=args.counts_per_gauss, prefix=args.prefix, options=options)
    if args.json:
        print(json.dumps(_json_document(cals, args, options, notes), indent=2, allow_nan=False))
    print(f"compasscal export: {args.export_format} -> {STDOUT_SHOWN if is_stdout(args.output) else args.output}"
          f"{' (' + str(len(notes)) + ' warning(s), see above)' if notes else ''}", file=sys.stderr)
    return 0


def _json_document(cals, args, options, notes) -> dict:
    """What --json prints: per calibration the parameters written and the orientation chosen."""
    from ..data.calibration import jsonable
    from ..export import recorded_instance
    from ..export.ardupilot import ardupilot_parameters
    from ..export.px4 import px4_parameters
    from ..export.options import ExportOptions
    from ..export.writer import file_options

    fmt = args.export_format
    planned: list[tuple[int, ExportOptions]]
    if fmt not in ("ardupilot", "px4"):
        planned = []
    elif args.instance == "all":   # as the file was written: the custom slots, COMPASS_MOTCT, EKF2_MAG_DELAY shared
        planned = [(inst, opts) for inst, opts, _ in file_options(cals, fmt, options, args.counts_per_gauss)]
    else:
        instance = args.instance if isinstance(args.instance, int) else recorded_instance(cals[0], fmt)
        planned = [((1 if fmt == "ardupilot" else 0) if instance is None else instance, options)]
    compasses = []
    for cal, (instance, opts) in zip(cals, planned):
        if fmt == "ardupilot":
            params, form = ardupilot_parameters(cal, instance=instance, counts_per_gauss=args.counts_per_gauss,
                                                options=opts)
        else:
            params, form = px4_parameters(cal, instance=instance, counts_per_gauss=args.counts_per_gauss,
                                          options=opts)
        rot = form.rotation
        compasses.append({"parameters": params, "field_strength": form.field_strength, "unit": form.unit,
                          "orientation": {"mode": rot.mode, "value": None if rot.nearest is None else
                                          (rot.nearest.value if rot.mode == "enum" else None),
                                          "nearest": None if rot.nearest is None else rot.nearest.label,
                                          "fitted_rotation_deg": rot.fitted_deg, "unexpressed_deg": rot.lost_deg,
                                          "heading_cost_deg": rot.heading_cost_deg}})
    return jsonable({"format": args.export_format, "output": args.output, "compasses": compasses,
                     "warnings": list(notes)})
