"""``compasscal extract``: a log (or CSV) as compasscal's internal table, written as CSV.

The table has the header ``t,mx,my,mz,ax,ay,az,gx,gy,gz`` (empty cell = not recorded), magnetometer in the log's
unit, accelerometer in m/s^2, gyro in rad/s, time in seconds from the first magnetometer sample; a log with a battery
current adds ``current_a`` (A, at each sample: the series ``flight`` fits a current term to and ``apply`` / ``heading``
take for one), so that a calibration with a current term applies to the table as to its log. Everything that is
not per-sample -- the magnetometer unit, the GPS fix, the autopilot's stored calibration, the log's axes, notes --
goes into a JSON sidecar ``<output>.meta.json`` beside it (both written atomically, the table first; the sidecar
records the size and SHA-256 of the table's bytes), so the CSV stays the plain table (10 columns, 11 with current_a) every command reads;
reading the table back, every command takes the unit and the GPS fix from the sidecar (``compasscal.io.sidecar``),
where --units or the header and the table's own columns do not say, as long as the table is the one written.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from ..data.recording import Recording
from ..io.sidecar import CURRENT_COLUMN, EXTRACT_COLUMNS as COLUMNS, TABLE, sidecar_path
from .common import add_input_options, body_input, check_outputs
from .fitted_input import read_once
from .parser import COMMANDS


def register(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "extract", help=COMMANDS["extract"],
        description="Read a log (format detected from its content) and write the internal table "
                    "t,mx,my,mz,ax,ay,az,gx,gy,gz as CSV (and current_a, the battery current in A at each sample, "
                    "for a log that logs one: a calibration with a current term applies to the table), plus a "
                    "<output>.meta.json sidecar with the unit, GPS fix and the autopilot's stored calibration.")
    parser.add_argument("log", help="log or CSV recording")
    parser.add_argument("-o", "--output", required=True, metavar="TABLE.csv", help="CSV table to write")
    parser.add_argument("--no-meta", action="store_true", help="do not write the .meta.json sidecar")
    add_input_options(parser)
    parser.set_defaults(func=run)
    return parser


def table_columns(rec, current_a: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The Recording as the 10 named columns (NaN where a quantity is not recorded), and ``current_a`` when given
    (the current at each sample, A)."""
    n = len(rec)
    nan = np.full(n, np.nan)
    cols: dict[str, np.ndarray] = {"t": rec.t_s if rec.t_s is not None else nan}
    for i, a in enumerate("xyz"):
        cols[f"m{a}"] = rec.mag[:, i]
    for prefix, arr in (("a", rec.accel_mps2), ("g", rec.gyro_rad_s)):
        for i, a in enumerate("xyz"):
            cols[f"{prefix}{a}"] = arr[:, i] if arr is not None else nan
    if current_a is not None:
        cols[CURRENT_COLUMN] = current_a
    return cols


def read_with_current(args: argparse.Namespace) -> tuple[Recording, np.ndarray | None]:
    """The input as ``load_input`` reads it, and for a log with a battery current, that current at each sample (A):
    ``io.recording_signal`` of the log read once, as apply and heading take a current term's signal from it. A CSV
    is read by ``load_input`` and gives none (its current_a column is not read). Read as ``read_once`` reads it:
    a log piped in keeps its current as a log named by its path does, and its copy's fingerprint (the sidecar
    records it)."""
    from ..io import recording_signal

    log = read_once(args, args.log)
    if isinstance(log, Recording):
        return log, None
    # the recording of compass --instance, checked and mapped as ``load_input`` does
    rec = body_input(args, lambda: log.recording(args.instance))
    return rec, None if log.current_a is None else recording_signal(log, "current", rec)


def sidecar(rec, args: argparse.Namespace | None = None, current: bool = False) -> dict:
    from ..data.calibration import jsonable
    from ..data.provenance import FINGERPRINT, recording_fingerprint

    gps = None
    if rec.gps is not None:
        gps = {"lat_deg": rec.gps.lat_deg, "lon_deg": rec.gps.lon_deg, "alt_km": rec.gps.alt_km,
               "time_utc": None if rec.gps.time is None else str(rec.gps.time)}
    return jsonable({"source": rec.source, "samples": len(rec), "units": rec.units, "accel_units": "mps2",
                      "gyro_units": "rad/s", "columns": list(COLUMNS) + ([CURRENT_COLUMN] if current else []),
                      "gps": gps, "dropped": rec.dropped,
                      # the log's own axes are in metadata["axes"]; the table holds them after this remapping
                      "remapped": {"axes": getattr(args, "mag_axes", None),
                                   "accel_axes": getattr(args, "accel_axes", None)},
                      # with the log's fingerprint: a calibration of the table is one of that log (export tells)
                      "metadata": {**rec.metadata, FINGERPRINT: (rec.metadata or {}).get(FINGERPRINT)
                                   or recording_fingerprint(rec.source)}})


def _sidecar_text(meta: dict) -> str:
    return json.dumps(meta, indent=2, allow_nan=False, default=repr) + "\n"


def run(args: argparse.Namespace) -> int:
    from ..core.atomic import write_text_atomic
    from ..io import write_table

    meta_path = None if args.no_meta else str(sidecar_path(args.output))
    check_outputs(files=[args.output, meta_path], inputs=[args.log])
    rec, current_a = read_with_current(args)
    meta = None if meta_path is None else sidecar(rec, args, current=current_a is not None)
    # the sidecar's text is tried before anything is written: a value JSON cannot hold fails before any file
    if meta is not None:
        _sidecar_text(meta)
    # an old sidecar at the path goes once the table is replaced (with --no-meta too: it is not this table's)
    written = write_table(args.output, table_columns(rec, current_a), sidecar_follows=meta is not None)
    if meta_path is not None and meta is not None:
        # the bytes written: reading the table back, a sidecar whose table was cut, edited or written over is not used
        write_text_atomic(meta_path, _sidecar_text({**meta, TABLE: written}))
    extra = []
    if rec.has_accel:
        extra.append("accel")
    if rec.has_gyro:
        extra.append("gyro")
    if current_a is not None:
        extra.append("current")
    if rec.gps is not None:
        extra.append(f"GPS {rec.gps.lat_deg:.5f},{rec.gps.lon_deg:.5f}")
    print(f"compasscal extract: {len(rec)} samples (mag in {rec.units}{', ' + ', '.join(extra) if extra else ''}) "
          f"-> {args.output}{' + ' + meta_path if meta_path else ''}"
          + ("" if meta_path else f"; read it back with --units {rec.units}"),
          file=sys.stderr)
    return 0
