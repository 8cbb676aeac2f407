"""The recording a calibration is applied to, read from the stream it was fitted to (``heading``, ``apply``).

A PX4 log has each compass raw (``sensor_mag``) and onboard-calibrated (``vehicle_magnetometer``); a calibration of
one applied to the other is silently wrong (``compasscal.heading.stream``). A log is read once, with the input
options (--units, --instance), the stream the calibration was fitted to is projected from it (saying so on standard
error when it is not the log's first) and checked and mapped as ``load_input`` does (--axes, --accel-axes,
--accel-sign): the same steps for the first stream and the switched one. The parsed log is kept for the current or
throttle of an interference term (``FittedInput.signal_source``). A CSV is read by ``load_input``. ``read_once``
is that one read (extract's too).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace

from ..data.calibration import Calibration
from ..data.recording import Recording
from ..io.log import Log
from ..io.sidecar import warn_stream_table
from .common import STDIN_SOURCE, body_input, from_stdin, input_path, is_copied, load_input


@dataclass(frozen=True)
class FittedInput:
    """The recording to apply the calibration to, and the log it was projected from (None for a CSV)."""

    recording: Recording
    log: Log | None
    #: what the recording was read from (the path given)
    path: str

    @property
    def signal_source(self) -> Log | str:
        """What ``compasscal.io.recording_signal`` reads the current or throttle from: the parsed log, else the
        path (a CSV's current_a / throttle columns)."""
        return self.path if self.log is None else self.log


def read_once(args: argparse.Namespace, path: str, sidecar: bool = True) -> Recording | Log:
    """The input at ``path`` read once with the input options: a CSV as ``load_input`` reads it, a log parsed, either
    named by ``path`` (standard input as such). Standard input, a pipe or a device (``is_copied``) is copied once and
    its copy read, with no sidecar (a table from it warned for as a stream's, ``warn_stream_table``) and the copy's
    fingerprint in the metadata: the copy is gone after this. ``sidecar`` False: ``path`` is already a copy."""
    from ..data.provenance import FINGERPRINT, recording_fingerprint
    from ..io import detect_format, read_log

    copied = is_copied(path)
    with input_path(path) as readable:   # a stream's format is told by its bytes: read from the one copy
        if detect_format(readable) == "csv":
            rec = load_input(args, readable, sidecar=sidecar and not copied)
            if path == "-":
                return from_stdin(rec)
            if not copied:
                return replace(rec, source=path)
            warn_stream_table(rec, readable, path)
            return replace(rec, source=path, metadata={FINGERPRINT: recording_fingerprint(readable),
                                                       **(rec.metadata or {})})
        log = read_log(readable, units=args.units)
        if copied:
            log = replace(log, metadata={**log.metadata, FINGERPRINT: recording_fingerprint(readable)})
    return replace(log, source=STDIN_SOURCE if path == "-" else path)


def load_fitted_input(args: argparse.Namespace, path: str, calibration: Calibration,
                      sidecar: bool = True) -> FittedInput:
    """``load_input(args, path)`` for a CSV; for a log, its stream of the kind ``calibration`` was fitted to (raw or
    onboard-calibrated) of compass --instance, with the input options; InputError (one line) when the log has no
    such stream. ``sidecar`` False: ``path`` is already a copy of a stream (``cli.common.is_copied``)."""
    from ..heading.stream import fitted_stream

    log = read_once(args, path, sidecar)
    if isinstance(log, Recording):
        return FittedInput(log, None, path)
    stream, note = fitted_stream(log, calibration, args.instance)
    if note:
        print(f"note: {note}", file=sys.stderr)
    return FittedInput(body_input(args, lambda: log.recording(stream=stream)), log, path)


__all__ = ["FittedInput", "read_once", "load_fitted_input"]
