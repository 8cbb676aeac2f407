"""The recording a calibration is applied to, read from the stream it was fitted to (``heading``, ``apply``).

A PX4 log has each compass raw (``sensor_mag``) and onboard-calibrated (``vehicle_magnetometer``); a calibration of
one applied to the other is silently wrong (``compasscal.heading.stream``). A log is read once, with the input
options (--units, --instance), the stream the calibration was fitted to is projected from it (saying so on standard
error when it is not the log's first) and checked and mapped as ``load_input`` does (--axes, --accel-axes,
--accel-sign): the same steps for the first stream and the switched one. The parsed log is kept for the current or
throttle of an interference term (``FittedInput.signal_source``). A CSV is read by ``load_input``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace

from ..data.calibration import Calibration
from ..data.recording import Recording
from ..io.log import Log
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


def load_fitted_input(args: argparse.Namespace, path: str, calibration: Calibration,
                      sidecar: bool = True) -> FittedInput:
    """``load_input(args, path)`` for a CSV; for a log, its stream of the kind ``calibration`` was fitted to (raw or
    onboard-calibrated) of compass --instance, with the input options; InputError (one line) when the log has no
    such stream. ``sidecar`` False: ``path`` is already a copy of a stream (``cli.common.is_copied``)."""
    from ..heading.stream import fitted_stream
    from ..io import detect_format, read_log

    sidecar = sidecar and not is_copied(path)
    with input_path(path) as readable:   # standard input ("-"), a pipe or a device: copied once, read once
        if detect_format(readable) == "csv":
            rec = load_input(args, readable, sidecar=sidecar)
            return FittedInput(from_stdin(rec) if path == "-" else replace(rec, source=path), None, path)
        log = replace(read_log(readable, units=args.units), source=STDIN_SOURCE if path == "-" else path)
    stream, note = fitted_stream(log, calibration, args.instance)
    if note:
        print(f"note: {note}", file=sys.stderr)
    return FittedInput(body_input(args, lambda: log.recording(stream=stream)), log, path)


__all__ = ["FittedInput", "load_fitted_input"]
