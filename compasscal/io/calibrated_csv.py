"""Calibrated readings written as CSV: ``compasscal apply`` as an API, streamed block by block for a plain CSV.

Every block is read, mapped to body axes, calibrated and written before the next is read, so a recording of any
length costs the memory of one block; the output goes to a temporary file that is renamed into place only when the
last block is written (``compasscal.core.atomic``). A recording that is not a plain CSV (a log, a CSV the careful parser
must read) is read whole and written by the same writer: the output is the same text either way.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, replace
from typing import Callable, Iterable

import numpy as np

from ..data.axes import to_body
from ..data.calibration import Calibration
from ..core.atomic import is_stdout
from ..core.errors import InputError
from ..data.recording import Recording, require_time_order
from ..data.unit_factor import require_readings_unit
from ..core.units import convert_field
from .csv_lines import row_lines
from .sidecar import warn_dropped_sidecar
from .csv_stream import BLOCK_BYTES, CsvBlockWriter, NotPlain, iter_csv_recordings

#: the magnitude check uses every this-many-th calibrated row of a streamed recording (its median is stable)
_CHECK_EVERY = 8
#: at most this many rows (3 MiB) held for the checks: a longer recording's stride doubles (2**17: every 8th row
#: of up to 1,048,576 rows, as before; the median of 65,536 rows or more is stable to 0.5 % of the scatter)
_CHECK_ROWS = 2 ** 17


@dataclass(frozen=True)
class ApplyOptions:
    """How to read the recording (as ``compasscal.io.read_recording``) and map it to body FRD (as
    ``compasscal.data.axes.to_body``)."""

    columns: str | None = None
    units: str | None = None
    accel_units: str = "auto"
    gyro_units: str = "rad/s"
    mag_axes: str | None = None
    accel_axes: str | None = None
    accel_sign: str = "specific-force"


@dataclass(frozen=True)
class ApplySummary:
    rows: int
    #: rows written with empty magnetometer cells (a reading that was missing)
    rows_missing: int
    #: the unit the readings were taken in when none was given or found (None: their own)
    adopted_units: str | None
    streamed: bool


def write_calibrated_csv(calibration: Calibration, source: str | os.PathLike, output: str | os.PathLike,
                         options: ApplyOptions = ApplyOptions(), *, block_bytes: int | None = None,
                         read_whole: Callable[[], Recording] | None = None,
                         signal_of: Callable[[Recording], np.ndarray] | None = None,
                         on_stream: Callable[[Recording], None] | None = None) -> ApplySummary:
    """Write ``W @ (raw - o)`` for every row of ``source`` to ``output`` (t, mx, my, mz, [ax, ay, az, gx, gy, gz]).

    A plain CSV streams, ``block_bytes`` of text at a time (default BLOCK_BYTES); anything else is read by
    ``read_whole()`` (default: ``read_recording`` with ``options``) and must already be mapped to body axes. A calibration with an interference term needs the
    recording's current or throttle per row: ``signal_of(recording)`` gives it, and the recording is read whole.
    ``on_stream(first)``: called with a streamed CSV's first block as read (before its axes are mapped), before
    anything is calibrated; a check of the table that raises there leaves nothing written (``read_whole`` checks a
    recording read whole).
    InputError when the calibrated field does not have the calibration's magnitude (units or sensor mismatch).
    """
    if calibration.interference is not None and signal_of is None:
        raise InputError(f"the calibration has a {calibration.interference['signal']} interference term: give "
                         "signal_of, the current or throttle of each row")
    blocks = None
    # the signal is the whole recording's: no streaming then; a bag directory is no CSV
    if calibration.interference is None and os.path.isfile(source):
        blocks = iter_csv_recordings(source, columns=options.columns, units=options.units,
                                     accel_units=options.accel_units, gyro_units=options.gyro_units,
                                     block_bytes=BLOCK_BYTES if block_bytes is None else block_bytes,
                                     reference_heading=False)
    if blocks is not None:
        try:
            return _write(calibration, _streamed(blocks, options, on_stream), output, streamed=True,
                          source=str(source))
        except NotPlain:
            pass  # a block the careful parser must read: start again with the whole file (nothing was written)
    if read_whole is None:
        from . import read_recording

        def read_whole() -> Recording:
            rec = read_recording(source, columns=options.columns, units=options.units,
                                 accel_units=options.accel_units, gyro_units=options.gyro_units)
            return _mapped(rec, options)
    return _write(calibration, [read_whole()], output, streamed=False, signal_of=signal_of, source=str(source))


def _streamed(blocks: Iterable[Recording], options: ApplyOptions,
              on_stream: Callable[[Recording], None] | None) -> Iterable[Recording]:
    for i, block in enumerate(blocks):
        if i == 0 and on_stream is not None:
            on_stream(block)
        yield _mapped(block, options)


def _mapped(rec: Recording, options: ApplyOptions) -> Recording:
    return to_body(rec, options.mag_axes, options.accel_axes, options.accel_sign)


def _write(cal: Calibration, blocks: Iterable[Recording], output, *, streamed: bool,
           signal_of: Callable[[Recording], np.ndarray] | None = None, source: str = "") -> ApplySummary:
    rows = missing = 0
    last_t: float | None = None     # the time order is checked across the blocks, as read_recording checks it
    adopted: str | None = None
    stated: str | None = None   # the unit the readings were read in (the first block's: every block's is the same)
    # a stream's checks on a bounded sample (memory stays one block's); a recording read whole is checked whole
    checked = EvenSample(_CHECK_ROWS, _CHECK_EVERY) if streamed else EvenSample(2 ** 62)
    writer = None
    from ..core.atomic import atomic_open  # looked up when writing (tests replace it)

    with atomic_open(output, "w", encoding="ascii", newline="") as handle:
        for rec in blocks:
            last_t = require_time_order(rec.t_s, source, first_row=2 + rows, before=last_t,
                                        line_of=row_lines(source) if streamed else None)  # the file's line
            if rec.metadata.get("units_source") == "default" and rec.units != cal.units:
                adopted = cal.units  # an assumed unit: take the calibration's (as compasscal apply always did)
                rec = replace(rec, units=cal.units)
            stated = rec.units if stated is None else stated
            out = cal.apply(_in_calibration_units(rec, cal), None if signal_of is None else signal_of(rec))
            columns = _columns(rec, out)
            if writer is None:
                writer = CsvBlockWriter(handle, list(columns))
            writer.write(columns)
            checked.add(out)
            rows += len(rec)
            missing += int(np.sum(~np.all(np.isfinite(out), axis=1)))
        if writer is None:
            raise InputError(f"{output}: nothing to write: the recording has no rows")
        calibrated = checked.rows()
        # before the output is put in place; the unit check first: it names the unit that fits
        require_readings_unit(cal, calibrated, stated or cal.units)
        cal.check_magnitude(calibrated)
    scatter = cal.scatter_warning(calibrated)   # the magnitude alike on the median, the spread another sensor's
    if scatter:
        warnings.warn(scatter, stacklevel=3)
    if not is_stdout(output):   # an extracted table's sidecar at the path describes the table replaced
        warn_dropped_sidecar(output)
    return ApplySummary(rows=rows, rows_missing=missing, adopted_units=adopted, streamed=streamed)


class EvenSample:
    """Every ``stride``-th of the rows added block by block (rows 0, stride, 2 stride, ... of them all), held in at
    most ``cap`` rows: when more would be held, every other held row is dropped and the stride doubles, so the
    sample stays evenly spread over the whole recording however long it is (a running check of a stream)."""

    def __init__(self, cap: int, stride: int = 1) -> None:
        self.cap, self.stride = max(1, cap), max(1, stride)
        self._parts: list[np.ndarray] = []
        self._held = self.seen = 0

    def add(self, block: np.ndarray) -> None:
        # a copy of a stride's rows: a view keeps all of `block` (every row: the block itself)
        kept = block if self.stride == 1 else block[(-self.seen) % self.stride::self.stride].copy()
        self._parts.append(kept)
        self._held += len(kept)
        self.seen += len(block)
        while self._held > self.cap:   # the held rows are rows 0, stride, 2 stride, ...: [::2] keeps 2 stride's
            held = np.concatenate(self._parts)[::2].copy()
            self._parts, self._held, self.stride = [held], len(held), 2 * self.stride

    def rows(self) -> np.ndarray:
        """The rows held, in order; an empty (0, 3) array when none were added."""
        return np.concatenate(self._parts) if self._parts else np.empty((0, 3))


def _in_calibration_units(rec: Recording, cal: Calibration) -> np.ndarray:
    if rec.units == cal.units:
        return rec.mag
    try:
        return convert_field(rec.mag, rec.units, cal.units)
    except InputError:
        raise InputError(f"the recording is in {rec.units} but the calibration in {cal.units}; "
                         f"pass --units {cal.units} if the readings are in fact in {cal.units}") from None


def _columns(rec: Recording, out: np.ndarray) -> dict[str, np.ndarray]:
    columns: dict[str, np.ndarray] = {}
    if rec.t_s is not None:
        columns["t"] = rec.t_s
    columns.update({"mx": out[:, 0], "my": out[:, 1], "mz": out[:, 2]})
    if rec.accel_mps2 is not None:
        columns.update({"ax": rec.accel_mps2[:, 0], "ay": rec.accel_mps2[:, 1], "az": rec.accel_mps2[:, 2]})
    if rec.gyro_rad_s is not None:
        columns.update({"gx": rec.gyro_rad_s[:, 0], "gy": rec.gyro_rad_s[:, 1], "gz": rec.gyro_rad_s[:, 2]})
    return columns


__all__ = ["ApplyOptions", "ApplySummary", "write_calibrated_csv"]
