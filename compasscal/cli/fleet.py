"""``compasscal fleet``: calibrate every log of a fleet on a Dask cluster; the fleet's compass-health page."""

from __future__ import annotations

import argparse
import os
import sys
import time

from ..core.errors import FitRefused, InputError
from ..fleet import FleetOptions, fleet_health, latest, open_client, read_rows, run_fleet
from ..fleet.runner import dashboard_of
from ..fleet.tasks import JOBS, LOG_SUFFIXES, list_logs
from ..flight.linear import STRUCTURES
from ..pipeline import MAX_HEADING_ERROR_DEG, MODELS
from .common import (Progress, _unit, add_accel_sign_option, add_dip_option, add_fit_options, add_reading_options,
                     add_signal_range, check_number, check_outputs)
from .heading import parse_date
from .parser import COMMANDS

STORAGE_NOTE = ("Workers read the logs by path: on a cluster of several machines the logs must be on storage every "
                "worker mounts under the same path (NFS, a shared volume), or at URLs fsspec reads (s3://, gs://, "
                "az://, ... with s3fs, gcsfs, adlfs installed on the workers), each copied to the worker once; the "
                "results are written by this process only.")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fleet", help=COMMANDS["fleet"],
                       description="Calibrate every log of a fleet (one task per log on a Dask cluster), append the "
                                   "results to a Parquet dataset, and rank the vehicles whose compasses need "
                                   "attention. " + STORAGE_NOTE,
                       epilog="examples: compasscal fleet logs/ --out fleet/ | compasscal fleet 'logs/**/*.ulg' "
                              "--out fleet/ --workers 8 --job calibrate | compasscal fleet logs/ --out fleet/ "
                              "--scheduler tcp://HOST:8786 | compasscal fleet --report fleet/")
    p.add_argument("inputs", nargs="*", metavar="LOGS",
                   help=f"folders (searched recursively for {'/'.join(LOG_SUFFIXES)}), globs (quote them; ** "
                        "recurses) or files; local paths or fsspec URLs (s3://bucket/logs/)")
    p.add_argument("-o", "--out", metavar="DIR", help="the fleet dataset: results/*.parquet and calibrations/*.json")
    p.add_argument("--report", metavar="DIR", nargs="?", const="",
                   help="write the fleet page (DIR/report/index.html) from the dataset in DIR (default: --out; with LOGS, of --out's dataset only)")
    p.add_argument("--job", default="flight", choices=JOBS,
                   help="flight: in-flight fit from the logged attitude (default); calibrate: the calibration "
                        "manoeuvre fit of 'compasscal calibrate'")
    cluster = p.add_argument_group("cluster")
    cluster.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                         help="local cluster: worker processes, one thread each (default: the cores, %(default)s)")
    cluster.add_argument("--scheduler", metavar="ADDRESS",
                         help="use a running Dask cluster (e.g. tcp://10.0.0.5:8786) instead of a local one; its "
                              "workers need compasscal installed and the logs at the same paths")
    cluster.add_argument("--force", action="store_true",
                         help="calibrate again logs already in the dataset (with the same options the new row "
                              "supersedes the old one and replaces its calibration file; other options write a "
                              "file of their own)")
    inputs = p.add_argument_group("input options (applied to every log)")
    inputs.add_argument("--units", type=_unit, default=None,
                        help="magnetometer unit of CSV logs (default: from the header)")
    inputs.add_argument("--date", default=None, help="flight: YYYY-MM-DD or decimal year for logs without GPS time")
    inputs.add_argument("--axes", default=None, metavar="SPEC", help="calibrate: magnetometer axes to body FRD")
    inputs.add_argument("--accel-axes", default=None, metavar="SPEC", help="calibrate: the same for the IMU")
    inputs.add_argument("--instance", default=None,
                        help="compass instance (0-based) or 'all' (default: all for flight, the first for calibrate)")
    inputs.add_argument("--model", default="auto",
                        help=f"calibrate: {', '.join(MODELS)}; flight: auto, {', '.join(STRUCTURES)} (default auto)")
    inputs.add_argument("--max-heading-error", type=float, default=MAX_HEADING_ERROR_DEG,
                        help="calibrate: refuse a fit whose predicted heading error exceeds this (deg, default "
                             "%(default)s)")
    add_dip_option(inputs, "calibrate: ")
    add_fit_options(inputs, "calibrate: ")
    add_reading_options(inputs, "calibrate: ")
    add_accel_sign_option(inputs, "calibrate: ")
    inputs.add_argument("--signal", default="auto", choices=("auto", "current", "throttle", "none"),
                        help="flight: interference signal (default: current if logged, else throttle)")
    inputs.add_argument("--field-model", default="auto", choices=("auto", "wmm2025", "wmmhr2025", "igrf14"),
                        help="flight: geomagnetic model")
    p.set_defaults(func=run)


def _options(args: argparse.Namespace) -> FleetOptions:
    allowed = MODELS if args.job == "calibrate" else ("auto",) + STRUCTURES
    if args.model not in allowed:
        raise InputError(f"--model {args.model!r} is not a {args.job} model; use one of: {', '.join(allowed)}")
    check_number("--max-heading-error", args.max_heading_error, 1e-6, 180.0, "deg")
    check_number("--field-strength", args.field_strength, 1e-12, unit="(input units)")
    date = parse_date(args.date)
    if date is not None and args.job == "flight":
        _check_model_date(args.date, date, args.field_model)
    return FleetOptions(job=args.job, units=args.units, date=date, axes=args.axes,
                        accel_axes=args.accel_axes, model=args.model, max_heading_error_deg=args.max_heading_error,
                        dip_deg=args.dip_deg, use_accel=not args.no_accel, field_strength=args.field_strength,
                        columns=args.columns, accel_units=args.accel_units, gyro_units=args.gyro_units,
                        accel_sign=args.accel_sign,
                        instance=args.instance or ("all" if args.job == "flight" else "0"),
                        signal=None if args.signal == "none" else args.signal, field_model=args.field_model,
                        signal_range=add_signal_range if args.job == "calibrate" else None)


def _check_model_date(text: str, year: float, field_model: str) -> None:
    """A --date outside the field model's window would fail every log of the batch, one by one: said once, now."""
    from ..geomag.coefficients import load_model

    model = load_model("igrf14" if field_model == "auto" else field_model)  # auto: IGRF-14 outside WMM's years
    if not model.valid_from_yr <= year <= model.valid_to_yr:
        raise InputError(f"--date {text}: outside {model.name}'s validity {model.valid_from_yr:.0f}-"
                         f"{model.valid_to_yr:.0f}; give the date of the flights"
                         + (", or --field-model igrf14 (1900-2030)" if field_model not in ("auto", "igrf14") else ""))


def _no_log_processed(result, out: str) -> FitRefused:
    """Exit 3 when every log the batch ran was refused or failed: a batch with nothing done has not succeeded."""
    from ..fleet.dataset import part_rows

    reasons: dict[str, int] = {}
    for row in part_rows(result.parts, ("message",)):
        reasons[row["message"] or "(no message)"] = reasons.get(row["message"] or "(no message)", 0) + 1
    top = max(reasons, key=lambda r: reasons[r]) if reasons else "unknown"
    return FitRefused(f"none of the {result.run} logs could be processed ({result.found} found, {result.skipped} "
                      f"skipped; most common reason, {reasons.get(top, 0)}x: {top[:200]}); the rows are in "
                      f"{os.path.join(os.path.normpath(out), 'results')}")


class _Reporter:
    """Progress on stderr: a bar on a terminal (or with --verbose), else a line at most every 10 s."""

    def __init__(self) -> None:
        self.bar = Progress.force if Progress.force is not None else sys.stderr.isatty()
        self._last = 0.0

    def __call__(self, s) -> None:
        now = time.monotonic()
        final = s.remaining == 0
        text = (f"{s.done} done, {s.failed} failed, {s.remaining} remaining, {s.logs_per_min:.1f} logs/min")
        if self.bar:
            filled = int(30 * (s.done + s.failed) / max(s.total, 1))
            sys.stderr.write(f"\rfleet [{'#' * filled}{'.' * (30 - filled)}] {text}" + ("\n" if final else ""))
            sys.stderr.flush()
        elif final or now - self._last >= 10.0:
            self._last = now
            print(f"fleet: {text}", file=sys.stderr)


def _batch(args: argparse.Namespace) -> None:
    options = _options(args)
    if "://" not in args.out and os.path.exists(args.out) and not os.path.isdir(args.out):
        raise InputError(f"--out {args.out}: is a file, not a folder; give a folder for the fleet dataset")
    read_rows(args.out, ("sha256",))  # a damaged dataset is said before a cluster is started
    for spec in args.inputs:   # and a folder or glob with no log in it
        list_logs(spec)
    client = open_client(scheduler=args.scheduler, workers=args.workers)
    link = dashboard_of(client)
    if link:
        print(f"dashboard: {link}", file=sys.stderr)
    try:
        result = run_fleet(args.inputs, args.out, options, client=client, force=args.force, progress=_Reporter())
    finally:
        client.close()
        if client.cluster is not None and not args.scheduler:
            client.cluster.close()
    if result.run and not result.ok:  # before the summary: a failed run prints nothing on standard output
        raise _no_log_processed(result, args.out)
    print(f"{result.found} logs found, {result.skipped} already in the dataset (skipped), {result.run} calibrated in "
          f"{result.seconds:.1f} s: {result.ok} ok rows, {result.failed_logs} logs refused or failed -> "
          f"{os.path.join(os.path.normpath(args.out), 'results')} ({len(result.parts)} new part(s))")


def _report(directory: str) -> None:
    from ..report.fleet_report import write_fleet_report  # matplotlib: loaded only when needed

    rows = latest(read_rows(directory))
    if not rows:
        raise InputError(f"{directory}: no fleet results (results/*.parquet); run compasscal fleet LOGS --out "
                         f"{directory} first")
    vehicles = fleet_health(rows)
    attention = [v for v in vehicles if v.needs_attention]
    print(f"{len(vehicles)} vehicles, {len(attention)} need attention" + (":" if attention else ""))
    for v in attention[:10]:
        print(f"  {v.vehicle}: {v.findings[0].message}" + (f" (+{len(v.findings) - 1} more)"
                                                          if len(v.findings) > 1 else ""))
    print(f"report -> {write_fleet_report(vehicles, os.path.join(directory, 'report'), rows=len(rows))}")


def _check_report_with_batch(args: argparse.Namespace) -> None:
    """With logs to calibrate, --report is the page of the dataset being written (--out's): another folder is
    refused before the batch runs (minutes of work, then "no fleet results"), and so is a page folder that cannot
    be created."""
    if args.report and os.path.realpath(args.report) != os.path.realpath(args.out):
        raise InputError(f"--report {args.report}: with logs to calibrate the page is of the --out dataset "
                         f"({os.path.join(args.out, 'report', 'index.html')}): give --report alone (no folder), or "
                         f"--report {args.out}; for another dataset's page run 'compasscal fleet --report DIR' apart")
    if "://" not in args.out:
        check_outputs(dirs=[os.path.join(args.out, "report")])


def run(args: argparse.Namespace) -> int:
    if args.inputs:
        if not args.out:
            raise InputError("give --out DIR for the results (the fleet dataset)")
        if args.report is not None:
            _check_report_with_batch(args)
        _batch(args)
    elif args.report is None:
        raise InputError("give the logs to calibrate (folders, globs or files) with --out DIR, or --report DIR")
    if args.report is not None:
        directory = args.report or args.out
        if not directory:
            raise InputError("--report needs the dataset's folder: --report DIR (or --out DIR)")
        _report(directory)
    return 0
