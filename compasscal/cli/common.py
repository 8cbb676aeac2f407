"""Options shared by every subcommand that reads a recording, and small CLI helpers."""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import shutil
import sys
import tempfile
import warnings
from dataclasses import replace
from typing import Callable, Iterator, Sequence, TextIO

from ..core.atomic import check_output, check_output_dir, is_stdout, output_target
from ..data.axes import ACCEL_SIGNS, parse_axes, to_body
from ..data.calibration import Calibration
from ..data.input_record import with_input_record
from ..data.recording import Recording
from ..io.sidecar import sidecar_path
from .axes_check import input_axes, require_same_axes
from ..core.errors import CompassCalError, InputError
from ..core.units import FIELD_UNITS_UT, normalise_unit
from ..pipeline.assumed_dip import MAX_GIVEN_DIP_DEG


def _unit(text: str) -> str:
    try:
        return normalise_unit(text)
    except InputError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_input_options(parser: argparse.ArgumentParser) -> None:
    """--units, --columns, --accel-units, --gyro-units, --instance, --axes (magnetometer), --accel-axes,
    --accel-sign. A signed spec may follow --axes / --accel-axes as its own word (``--axes -x,y,z``, see
    ``join_signed_axes``)."""
    group = parser.add_argument_group("input")
    group.add_argument("--units", type=_unit, metavar="|".join(sorted(FIELD_UNITS_UT, key=str.lower)),
                       help="magnetometer unit of the input (default: from the log, or a unit in the CSV header, "
                            "else raw counts)")
    add_reading_options(group)
    group.add_argument("--instance", type=int, default=None,
                       help="sensor instance in a log with several magnetometers (default: the first)")
    group.add_argument("--axes", dest="mag_axes", default=None, metavar="SPEC",
                       help="how the magnetometer's axes map to body FRD, e.g. frd (default), enu, flu, "
                            "or x,-y,-z")
    group.add_argument("--accel-axes", default=None, metavar="SPEC",
                       help="the same for the accelerometer and gyro (default: same as --axes)")
    add_accel_sign_option(group)


def add_reading_options(group: argparse._ActionsContainer, scope: str = "") -> None:
    """--columns, --accel-units, --gyro-units: how a CSV's columns are read (``add_input_options``; fleet's batch)."""
    group.add_argument("--columns", help=scope + "CSV column names to use: mx,my,mz[,ax,ay,az[,gx,gy,gz]]")
    group.add_argument("--accel-units", default="auto", choices=("auto", "g", "mps2"),
                       help=scope + "accelerometer unit in a CSV (default: detected from its magnitude)")
    group.add_argument("--gyro-units", default="rad/s", choices=("rad/s", "deg/s"),
                       help=scope + "gyro unit in a CSV")


#: the reading options of a CSV's columns (``add_reading_options``), by their argparse dest, with their defaults
CSV_READING_DEFAULTS = {"columns": None, "accel_units": "auto", "gyro_units": "rad/s"}


def refuse_csv_options(args: argparse.Namespace, input_format: str, shown: str,
                       others: Sequence[tuple[str, str]] = ()) -> None:
    """InputError (one line) where a CSV's reading option (--columns, --accel-units, --gyro-units) is given for an
    input that is no CSV (``input_format``: ``io.detect_format``'s, or "mavlink"; ``shown``: the input as named):
    a log names its own fields and units, so the option would be ignored silently. ``others``: the (format, shown)
    of a multi-input command's other recordings, read with the same options: refused only when none is a CSV (the
    option reads the CSV ones)."""
    from ..io import describe_format

    given = [f"--{dest.replace('_', '-')} {getattr(args, dest)}" for dest, default in CSV_READING_DEFAULTS.items()
             if getattr(args, dest, default) != default]
    inputs = [(input_format, shown), *others]
    if given and all(fmt != "csv" for fmt, _ in inputs):
        what = ", ".join(f"{name} is {describe_format(fmt)}" for fmt, name in inputs)
        names = "names its" if len(inputs) == 1 else "name their"
        raise InputError(f"{', '.join(given)}: for a CSV's columns only; {what}, which {names} own fields and units "
                         f"(the option{'s' if len(given) > 1 else ''} would be ignored): "
                         f"drop {'them' if len(given) > 1 else 'it'}")


def refuse_instance(args: argparse.Namespace, formats: Sequence[str]) -> None:
    """InputError (one line) for --instance when every recording read with it (``formats``, as ``refuse_csv_options``
    takes them) is a CSV table: a table holds one magnetometer, a log's readers pick theirs by it."""
    if args.instance is not None and all(fmt == "csv" for fmt in formats):
        raise InputError(f"--instance {args.instance}: a CSV table holds one magnetometer (--instance picks one of "
                         "a log's); drop --instance, or choose the columns with --columns")


def refuse_unread_options(args: argparse.Namespace, recordings: Sequence[Recording]) -> None:
    """``refuse_csv_options`` and ``refuse_instance`` judged on all of a multi-input command's ``recordings`` (read
    with ``alone=False``, the same options for each): an option is refused only when no recording reads it."""
    # one recording named for several steps is named once
    named = list(dict.fromkeys((str(r.metadata.get("format", "csv")), os.path.basename(str(r.source)))
                               for r in recordings))
    if named:
        refuse_instance(args, [fmt for fmt, _ in named])
        refuse_csv_options(args, *named[0], others=named[1:])


def add_accel_sign_option(group: argparse._ActionsContainer, scope: str = "") -> None:
    group.add_argument("--accel-sign", default="specific-force", choices=ACCEL_SIGNS,
                       help=scope + "what the accelerometer logs: specific force (reads -g along down at rest; "
                                    "default) or the gravity direction (negated on reading; the gyro is not affected)")


def add_fit_options(parser: argparse._ActionsContainer, scope: str = "") -> None:
    """--no-accel and --field-strength, as calibrate, live and fleet take them (``run_calibration``'s use_accel and
    field_strength)."""
    parser.add_argument("--no-accel", action="store_true",
                        help=scope + "ignore the accelerometer (magnetometer-only fit, frame sensor: no rotation to "
                                     "the body is fitted, the gyro's measure of it included)")
    parser.add_argument("--field-strength", type=float,
                        help=scope + "expected |field| in the input's units (default: fitted)")


#: the recording's source when it came from standard input ("-")
STDIN_SOURCE = "<standard input>"


@contextlib.contextmanager
def stdin_copy() -> Iterator[str]:
    """``-``: standard input (a CSV table, as in a file) copied to a private temporary file, whose path the readers
    take; copied in pieces, so a long recording is never held in memory."""
    if sys.stdin is None or sys.stdin.isatty():
        raise InputError("'-' reads the recording from standard input, which is a terminal: pipe a CSV in, "
                         "e.g. 'compasscal calibrate - < rec.csv'")
    with tempfile.TemporaryDirectory(prefix="compasscal-stdin-") as tmp:
        path = os.path.join(tmp, "stdin")
        with open(path, "wb") as handle:
            shutil.copyfileobj(sys.stdin.buffer, handle, 1 << 20)
        if not os.path.getsize(path):
            raise InputError("'-': standard input is empty: pipe a CSV recording in, "
                             "e.g. 'compasscal calibrate - < rec.csv'")
        try:   # read with sidecar=False (none beside the copy): from_stdin's warning names standard input
            yield path
        except CompassCalError as err:   # the readers name the file they read: this one is not the user's
            if err.args and isinstance(err.args[0], str) and path in err.args[0]:
                err.args = (err.args[0].replace(path, "'-' (standard input)"), *err.args[1:])
            raise


@contextlib.contextmanager
def input_path(path: str) -> Iterator[str]:
    """A path the readers can open more than once: ``path`` itself, or a temporary copy of standard input
    (``-``) or of a pipe or device (``is_copied``: read it with ``sidecar=False``)."""
    from ..io import regular_file

    if path == "-":
        with stdin_copy() as copy:
            yield copy
    else:
        with regular_file(path) as copy:
            yield str(copy)


def is_copied(path: str) -> bool:
    """Whether ``input_path(path)`` gives a temporary copy (standard input, a pipe, a device), beside which there is
    no sidecar to read."""
    from ..io import is_stream

    return path == "-" or is_stream(path)


def _read_stdin(read: Callable[[str, bool], Recording]) -> Recording:
    with stdin_copy() as path:
        return from_stdin(read(path, False))


def from_stdin(rec: Recording) -> Recording:
    """A recording read from a copy of standard input, named so."""
    # a CSV read from a file is known as one by its name; this one has none
    from ..data.provenance import FINGERPRINT, recording_fingerprint
    from ..io.sidecar import warn_stream_table

    warn_stream_table(rec, rec.source, "'-' (standard input)")   # standard input has no sidecar beside it
    # the copy is still there: its fingerprint identifies the recording once the copy is gone
    return replace(rec, source=STDIN_SOURCE, metadata={"format": "csv", FINGERPRINT: recording_fingerprint(rec.source),
                                                       **(rec.metadata or {})})


def model_choices() -> tuple[str, ...]:
    """``--model`` choices as plain text: argparse words an invalid choice with each choice's repr, which for the
    ``Model`` enum is ``<Model.MINMAX: 'minmax'>``."""
    from ..pipeline import MODELS

    return tuple(str(getattr(m, "value", m)) for m in MODELS)


def load_input(args: argparse.Namespace, path: str, max_samples: int | None = None,
               sidecar: bool = True, alone: bool = True) -> Recording:
    """Read ``path`` with the input options and map its axes to body FRD (``max_samples``, ``sidecar``: see
    read_recording; standard input, ``-``, is read without a sidecar, ``from_stdin`` warning for it; ``alone``:
    see ``body_input``).

    A reader that knows its axes are FLU (ROS sensor_msgs, REP-103) gets them mapped to FRD by default; --axes
    overrides. The mapping used is left in ``args.mag_axes`` so that it is recorded with the calibration.
    """
    from ..io import read_recording

    def read(p: str, beside: bool = sidecar) -> Recording:
        return read_recording(p, columns=args.columns, units=args.units, accel_units=args.accel_units,
                              gyro_units=args.gyro_units, instance=args.instance, max_samples=max_samples,
                              sidecar=beside)

    return body_input(args, lambda: _read_stdin(read) if path == "-" else read(path), alone)


def body_input(args: argparse.Namespace, read: Callable[[], Recording], alone: bool = True) -> Recording:
    """The recording ``read()`` gives (read with the input options), checked against them and mapped to body FRD
    as ``load_input`` explains; for a caller that reads the input its own way (``cli.fitted_input``). A bad
    --axes / --accel-axes is refused before anything is read (a long recording would be read for nothing).
    ``alone=False``: one of several recordings read with the same options, whose caller judges the CSV options and
    --instance on all of them (``refuse_unread_options``: a CSV's --accel-units is no error for a log beside it)."""
    for spec in (args.mag_axes, args.accel_axes):
        if spec:
            parse_axes(spec)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec = read()
    if alone:   # judged on what was read: a pipe's first bytes cannot be looked at before its copy is read
        refuse_unread_options(args, [rec])
    auto = not (args.mag_axes or args.accel_axes) and rec.metadata.get("axes") == "flu"
    for w in caught:
        # the reader's advice to pass --axes is moot once the user has, or once it is applied here
        if not ((args.mag_axes or args.accel_axes or auto) and "pass --axes" in str(w.message)):
            warnings.warn(w.message, w.category, stacklevel=2)
    _say_sidecar(rec)
    if auto:
        args.mag_axes = "flu"
        print(f"note: {rec.metadata.get('format', 'the input')} data are in FLU body axes (REP-103): mapped to FRD "
              "(--axes flu); pass --axes to override", file=sys.stderr)
    return to_body_axes(rec, args)


def _say_sidecar(rec: Recording) -> None:
    """A note on standard error of what a table `compasscal extract` wrote took from its sidecar (``io.sidecar``)."""
    from ..io.sidecar import UNITS_FROM_SIDECAR

    side = rec.metadata.get("sidecar")
    if not side:
        return
    used = ([f"unit {rec.units}"] if rec.metadata.get("units_source") == UNITS_FROM_SIDECAR else []) + (
        [f"GPS fix {rec.gps.lat_deg:.5f}, {rec.gps.lon_deg:.5f}"] if rec.gps is not None else [])
    if used:
        print(f"note: the log's {' and '.join(used)} from {os.path.basename(side)} (the sidecar compasscal extract "
              "wrote)", file=sys.stderr)


def to_body_axes(rec: Recording, args: argparse.Namespace) -> Recording:
    """``rec`` with the axis options (--axes, --accel-axes, --accel-sign) applied, as ``load_input`` applies them."""
    return to_body(rec, args.mag_axes, args.accel_axes, getattr(args, "accel_sign", "specific-force"))


#: options whose value is an axis spec, which may start with a minus sign
_AXES_OPTIONS = ("--axes", "--accel-axes")


def join_signed_axes(argv: list[str]) -> list[str]:
    """``--axes -x,y,z`` -> ``--axes=-x,y,z`` (also --accel-axes). argparse takes any word that starts with '-'
    and is not a negative number for an option, so it would stop at ``-x,y,z`` with "expected one argument";
    this pre-pass joins the option and the following word when that word parses as an axis spec or has a comma
    (``-x,-y``: refused then by the spec's own message, not argparse's)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        word = argv[i]
        following = argv[i + 1] if i + 1 < len(argv) else ""
        # a word with a comma is no option: a spec, maybe a bad one (-x,-y), which the spec parser then names
        if word in _AXES_OPTIONS and following.startswith("-") and (
                _is_spec(following) or ("," in following and not following.startswith("--"))):
            out.append(f"{word}={argv[i + 1]}")
            i += 2
            continue
        out.append(word)
        i += 1
    return out


def _is_spec(word: str) -> bool:
    try:
        parse_axes(word, allow_left_handed=True)  # a mirror is refused later, with its own message
    except InputError:
        return False
    return True


class Progress:
    """A one-line progress indicator on stderr (only when stderr is a terminal, or forced)."""

    #: set by --verbose (True): shown even when stderr is not a terminal
    force: bool | None = None

    def __init__(self, label: str, enabled: bool | None = None) -> None:
        self.label = label
        if enabled is None:
            enabled = Progress.force if Progress.force is not None else sys.stderr.isatty()
        self.enabled = enabled
        self._last = -1

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        pct = int(max(0.0, min(1.0, fraction)) * 100)
        if pct != self._last:
            self._last = pct
            sys.stderr.write(f"\r{self.label}: {pct:3d}%")
            sys.stderr.flush()
            if pct >= 100:
                sys.stderr.write("\n")


def adopt_calibration_units(rec: Recording, units: str) -> Recording:
    """A recording whose unit was only assumed (no --units, none in the header) is taken in the calibration's unit;
    one whose unit is known keeps it (and is converted where it is used)."""
    if rec.metadata.get("units_source") == "default" and rec.units != units:
        from dataclasses import replace

        print(f"note: no unit given or in the header: readings taken in the calibration's unit ({units})",
              file=sys.stderr)
        return replace(rec, units=units)
    return rec


def add_signal_range(prov: dict, path: str, rec: Recording) -> dict:
    """``export.motor.with_signal_range`` (``data.input_record.SignalRange``), imported only when an autopilot log
    asks for it: the export package is a layer above live and fleet, which are handed this function."""
    from ..export.motor import with_signal_range

    return with_signal_range(prov, path, rec)


def record_input(cal: Calibration, rec: Recording, args: argparse.Namespace, path: str) -> Calibration:
    """``cal`` recording the axis mappings (``input_axes``) and the provenance of ``rec``, read from ``path`` with
    the input options ``args`` (``data.input_record.with_input_record``, as every command that calibrates does)."""
    return with_input_record(cal, rec, input_axes(args), path, add_signal_range)


def summary_stream(args: argparse.Namespace, stdout_taken: bool = False, delivered: bool = True) -> TextIO:
    """Where a command's summary and its "written to" lines go: standard output, standard error when standard
    output carries a document (``stdout_taken``: --json, -o -), or nowhere (a sink) with -q when the results were
    delivered as files or a document (``delivered``): -q prints nothing but a failure's error then. A summary that
    is the only output (no file asked for) is printed even with -q, as calibrate does."""
    if getattr(args, "quiet", False) and delivered:
        return io.StringIO()
    return sys.stderr if stdout_taken else sys.stdout


#: options naming a file or folder to write, by their argparse dest
_OUTPUT_OPTIONS = {"output": "-o/--output", "out": "-o/--out"}


def refuse_empty_outputs(args: argparse.Namespace) -> None:
    """``-o ""`` (an unset shell variable) is an output not named, not an output not wanted: refused for every
    command before anything runs (some would otherwise skip the file and exit 0)."""
    for dest, flag in _OUTPUT_OPTIONS.items():
        value = getattr(args, dest, None)
        if isinstance(value, str) and not value.strip():
            raise InputError(f"{flag} {value!r}: the output name is empty; give a file name (an unset shell "
                             "variable?)")


def check_outputs(files=(), dirs=(), inputs=(), stdout_ok: bool = False) -> None:
    """Check every output before the first is written: each file writable atomically and none of them an input or
    an input's sidecar (InputError otherwise), each report folder creatable. ``None`` entries (options not given) are skipped.
    ``-`` (standard output) only where ``stdout_ok``: the commands whose summary moves to standard error for it
    (calibrate, apply, heading, export), which write it through ``atomic_open`` as a file; the others print on
    standard output and write sidecars beside their files."""
    files = [f for f in files if f]
    if not stdout_ok and any(is_stdout(f) for f in files):
        raise InputError("-o -: this command writes files, not standard output (only calibrate, apply, heading and "
                         "export write their result there); give a file name")
    inputs = [i for i in inputs if i]
    # an input table's sidecar (extract's .meta.json beside it) is read with it: writing over it loses its unit
    inputs += [side for side in map(sidecar_path, inputs) if side.exists()]
    for path in files:
        check_output(path, inputs)
    for directory in dirs:
        if directory:
            check_output_dir(directory)
    files = [f for f in files if not is_stdout(f)]   # standard output is no file: it cannot clash with one
    targets = [output_target(f) for f in files]
    if len(set(targets)) < len(targets):
        raise InputError(f"two outputs name the same file ({', '.join(files)}): give each its own name")
    for directory in (d for d in dirs if d):   # the report folder would be made first, the file then refused
        clash = next((f for f, t in zip(files, targets) if t == output_target(directory)), None)
        if clash is not None:
            raise InputError(f"{directory}: is both the output file and the report folder: give the report "
                             "its own folder")


#: --dip-deg's help, as calibrate, live and fleet take it (each adds where it applies)
DIP_HELP = (f"the site's magnetic inclination (deg, |D| <= {MAX_GIVEN_DIP_DEG:.2f}: nearer a magnetic pole the "
            "horizontal field is too weak for a compass; e.g. from compasscal field --lat --lon --date), used where the "
            "recording does not measure the dip (no accelerometer, or too few samples at rest): the predicted "
            "heading error is stated and judged at |D| instead of the upper end of the assumed span; where the "
            "recording measures the dip, the measured one is used")


def add_dip_option(parser: argparse._ActionsContainer, scope: str = "") -> None:
    """--dip-deg D (``pipeline.assumed_dip.check_given_dip`` checks it, in each command's run)."""
    parser.add_argument("--dip-deg", type=float, metavar="D", help=scope + DIP_HELP)


def check_number(option: str, value: float | None, low: float = -math.inf, high: float = math.inf,
                 unit: str = "") -> None:
    """InputError unless ``value`` (None: option not given) is a finite number in [low, high]."""
    if value is None:
        return
    if not (math.isfinite(value) and low <= value <= high):
        span = ("" if math.isinf(low) and math.isinf(high) else f" >= {low:g}" if math.isinf(high)
                else f" <= {high:g}" if math.isinf(low) else f" in [{low:g}, {high:g}]")
        raise InputError(f"{option} {value:g}: expected a finite number{span}{' ' + unit if unit else ''}")


def check_location(lat: float | None, lon: float | None, alt_km: float | None = None) -> None:
    """Latitude -90..90 and longitude -180..360 deg (east positive), a finite height (its range is the field
    model's to judge: it may be extrapolated on request)."""
    check_number("--lat", lat, -90.0, 90.0, "deg")
    check_number("--lon", lon, -180.0, 360.0, "deg")
    check_number("--alt-km", alt_km, unit="km above the WGS84 ellipsoid")
