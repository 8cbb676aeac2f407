"""``compasscal apply``: apply a calibration file to a recording and write calibrated readings."""

from __future__ import annotations

import argparse

import numpy as np

from ..calibration import Calibration
from ..errors import InputError
from ..flight.inputs import recording_signal
from ..io import write_table
from ..units import convert_field
from .common import add_input_options, adopt_calibration_units, check_outputs, load_input, warn_if_axes_differ


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("apply", help="apply a calibration file to a recording",
                       description="Write calibrated readings W @ (raw - o); rows with NaN stay NaN.")
    p.add_argument("calibration", help="calibration file (compasscal/1 JSON)")
    p.add_argument("input", help="recording to calibrate; '-' reads a CSV from standard input")
    p.add_argument("-o", "--output", required=True, help="CSV to write (t, mx, my, mz, [ax, ay, az, gx, gy, gz])")
    add_input_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_outputs(files=[args.output], inputs=[args.calibration, args.input])
    cal = Calibration.load(args.calibration)
    warn_if_axes_differ(cal, args)
    rec = adopt_calibration_units(load_input(args, args.input), cal.units)
    if rec.units != cal.units:
        try:
            mag = convert_field(rec.mag, rec.units, cal.units)
        except InputError:
            raise InputError(f"the recording is in {rec.units} but the calibration in {cal.units}; "
                             f"pass --units {cal.units} if the readings are in fact in {cal.units}") from None
    else:
        mag = rec.mag
    signal = recording_signal(args.input, cal.interference["signal"], rec) if cal.interference else None
    out = cal.apply(mag, signal)
    cal.check_magnitude(out)
    columns: dict[str, np.ndarray] = {}
    if rec.t_s is not None:
        columns["t"] = rec.t_s
    columns.update({"mx": out[:, 0], "my": out[:, 1], "mz": out[:, 2]})
    if rec.accel_mps2 is not None:
        columns.update({"ax": rec.accel_mps2[:, 0], "ay": rec.accel_mps2[:, 1], "az": rec.accel_mps2[:, 2]})
    if rec.gyro_rad_s is not None:
        columns.update({"gx": rec.gyro_rad_s[:, 0], "gy": rec.gyro_rad_s[:, 1], "gz": rec.gyro_rad_s[:, 2]})
    write_table(args.output, columns)
    n_nan = int(np.sum(~np.all(np.isfinite(out), axis=1)))
    print(f"{len(rec)} samples calibrated ({cal.units}, accel in m/s^2) -> {args.output}"
          + (f"; {n_nan} rows with missing readings kept as empty" if n_nan else ""))
    return 0
