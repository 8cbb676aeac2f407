"""``compasscal export``: a calibration file as ArduPilot/PX4 parameters, a C header or compasscal JSON."""

from __future__ import annotations

import argparse
import sys

from ..export import COUNTS_PER_GAUSS_RANGE, EXPORT_FORMATS
from .common import check_outputs


def register(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "export", help="write a calibration as autopilot parameters, a C header or JSON",
        description="Export a compasscal calibration: ardupilot (.param, COMPASS_OFS/DIA/ODI/SCALE in mGauss), "
                    "px4 (QGC .params, CAL_MAGn_*OFF/*SCALE/*ODIAG in gauss), c (C99 header with "
                    "<prefix>_apply()), json (compasscal/1). Autopilots take only a symmetric matrix: a "
                    "calibration that holds a rotation is exported as its symmetric part, with a warning "
                    "giving the heading error that costs. Parameters the autopilot itself would reject (ArduPilot: "
                    "diagonal outside 0.2..5, |off-diagonal| >= 1, offsets over COMPASS_OFFS_MAX 1800 mGauss) are "
                    "refused; ones it would flag (PX4: offsets over 1.3 gauss) and a matrix far from identity are "
                    "warned about.")
    parser.add_argument("calibration", metavar="CAL.json", help="calibration file (compasscal/1)")
    parser.add_argument("--format", required=True, choices=EXPORT_FORMATS, dest="export_format")
    parser.add_argument("--instance", type=int, default=None, metavar="N",
                        help="which sensor, in the autopilot's own numbering, which differs per format: "
                             "ardupilot is 1-based, 1..3 (default 1; e.g. --instance 2 writes COMPASS_OFS2_X, "
                             "COMPASS_DIA2_X, ...); px4 is 0-based, 0..3 (default 0; e.g. --instance 2 writes "
                             "CAL_MAG2_XOFF, ...); c and json take no --instance. Log readers (compasscal extract "
                             "--instance) are 0-based, so ArduPilot's second compass is extract --instance 1 but "
                             "export --format ardupilot --instance 2")
    lo, hi = COUNTS_PER_GAUSS_RANGE
    parser.add_argument("--counts-per-gauss", type=float, default=None, metavar="X",
                        help=f"sensor scale (LSB per gauss, {lo:g}..{hi:g}) to export a calibration made in raw "
                             "counts; refused for a calibration already in a physical unit")
    parser.add_argument("--prefix", default="compasscal", metavar="NAME",
                        help="--format c only: C identifier prefix of the header's symbols (NAME_offset, "
                             "NAME_matrix, NAME_apply) and of its include guard NAME_CALIBRATION_H; give each "
                             "compass its own to include several headers in one file (default compasscal)")
    parser.add_argument("-o", "--output", required=True, metavar="FILE", help="file to write (atomically)")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from ..calibration import Calibration
    from ..export import check_instance, export_calibration

    check_instance(args.export_format, args.instance)  # before reading the file: a usage error is one line
    check_outputs(files=[args.output], inputs=[args.calibration])
    cal = Calibration.load(args.calibration)
    notes = export_calibration(cal, args.export_format, args.output, instance=args.instance,
                               counts_per_gauss=args.counts_per_gauss, prefix=args.prefix)
    print(f"compasscal export: {args.export_format} -> {args.output}"
          f"{' (' + str(len(notes)) + ' warning(s), see above)' if notes else ''}", file=sys.stderr)
    return 0
