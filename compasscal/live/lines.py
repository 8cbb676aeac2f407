"""Text lines from a serial port, UDP or stdin -> magnetometer (and accelerometer, gyro) samples.

Formats, recognised line by line (a stream may switch between them; anything else is counted as malformed and
shown, never fatal):

* CSV with a header naming the columns (found by name as in ``compasscal.io.csv``: ``mx,my,mz``, ``mag_x``, ...;
  ``--columns`` picks them by name); a unit in the header (``mx_uT``) is used as in a CSV file;
* positional numbers ``mx,my,mz[,ax,ay,az[,gx,gy,gz]]`` (comma, semicolon, tab or space separated);
* PJRC MotionCal's ``Raw:ax,ay,az,gx,gy,gz,mx,my,mz`` (int16; MotionCal's scales: 8192 counts per g, 16 counts per
  deg/s, 10 counts per uT, i.e. its G_PER_COUNT, DEG_PER_SEC_PER_COUNT and UT_PER_COUNT), and Adafruit's
  ``Uni:`` variant of the same nine values in m/s^2, rad/s and uT;
* ``key=value`` pairs (``mx=1.2 my=-3 mz=40 ax=0 ...``, keys matched like CSV header names).

Units: the magnetometer unit is ``--units`` (else the header's, else raw counts); MotionCal lines are in uT
whatever the option says. The accelerometer unit is ``--accel-units`` or, with ``auto``, detected from the median
magnitude of the first samples (as the CSV reader does); a stated unit is checked on those same samples by the
CSV reader's check (``io.csv.accel_scale``): one in which gravity is not ~9.8 m/s^2 (``--accel-units g`` on m/s^2
data, or the reverse) is refused in its one line naming the unit that fits, shown as a note, and the accelerometer is
ignored (the magnetometer-only fit still runs), as with an undetectable unit. Until the unit is told or checked the
accelerometer values are held back (magnetometer only). The gyro is in ``--gyro-units``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..io.csv import GYRO_UNITS, accel_scale, column_key, find_columns, unit_from_header
from ..core.units import STANDARD_GRAVITY_MPS2, normalise_unit

#: MotionCal's fixed scales of its "Raw:" integers (imuread.h: G_PER_COUNT = 1/8192, DEG_PER_SEC_PER_COUNT = 1/16,
#: UT_PER_COUNT = 0.1)
MOTIONCAL_G_PER_COUNT = 1.0 / 8192.0
MOTIONCAL_DPS_PER_COUNT = 1.0 / 16.0
MOTIONCAL_UT_PER_COUNT = 0.1
#: accelerometer samples looked at before the unit is detected with --accel-units auto
ACCEL_DETECT_SAMPLES = 20
#: malformed lines kept (the newest) to show the user what arrived
MALFORMED_KEEP = 5

_SPLIT = re.compile(r"[,;\t ]+")
_KV = re.compile(r"([A-Za-z_][\w.\-\[\]]*)\s*[=:]\s*([-+0-9.eEinfINFaA]+)")


@dataclass
class Samples:
    """A batch of samples, one row each: ``mag`` in ``units``; accelerometer in m/s^2, gyro in rad/s (NaN rows
    where a line had none); ``t_s`` the recording's time (s) of each row where the source has one (a replay)."""

    mag: np.ndarray
    accel_mps2: np.ndarray
    gyro_rad_s: np.ndarray
    units: str
    t_s: np.ndarray | None = None

    def __len__(self) -> int:
        return self.mag.shape[0]


def empty_samples(units: str) -> Samples:
    nan = np.empty((0, 3))
    return Samples(nan, nan.copy(), nan.copy(), units)


class LineParser:
    """Stateful parser: remembers the CSV header, the detected accelerometer unit and counts malformed lines."""

    def __init__(self, *, units: str | None = None, columns: str | None = None, accel_units: str = "auto",
                 gyro_units: str = "rad/s") -> None:
        self.units_option = normalise_unit(units) if units else None
        self.header_units: str | None = None
        self.motioncal = False
        self.columns = [c.strip() for c in columns.split(",")] if columns else None
        if self.columns is not None and len(self.columns) not in (3, 6, 9):
            raise InputError("--columns takes 3 (mag), 6 (mag, accel) or 9 (mag, accel, gyro) column names")
        if gyro_units not in GYRO_UNITS:
            raise InputError(f"unknown gyro unit {gyro_units!r}; use rad/s or deg/s")
        self.accel_units = accel_units
        self.gyro_scale = np.pi / 180.0 if gyro_units == "deg/s" else 1.0
        accel_scale(None, accel_units, "") if accel_units != "auto" else None  # an unknown unit: refused now
        self.accel_scale: float | None = None  # set once the first samples have told (auto) or checked the unit
        self._accel_pending: list[np.ndarray] = []
        self.header: list[int] | None = None  # column indices: 3, 6 or 9 of them
        self.lines = 0
        self.malformed = 0
        self.malformed_examples: list[str] = []
        self.notes: list[str] = []

    @property
    def units(self) -> str:
        if self.motioncal:
            return "uT"
        return self.units_option or self.header_units or "counts"

    @property
    def units_source(self) -> str:
        return "option" if self.units_option or self.motioncal else ("header" if self.header_units else "default")

    def _bad(self, line: str) -> None:
        self.malformed += 1
        self.malformed_examples = (self.malformed_examples + [line[:80]])[-MALFORMED_KEEP:]

    def parse(self, lines: list[str]) -> Samples:
        """Parse complete lines (without their line ends); return the samples they hold."""
        rows: list[list[float]] = []
        motion: list[bool] = []  # MotionCal rows are already in uT, m/s^2, rad/s
        for raw in lines:
            line = raw.strip().strip("\x00")
            if not line or line.startswith("#"):
                continue
            self.lines += 1
            head = line[:4]
            if head in ("Raw:", "Uni:"):
                values = _numbers(_SPLIT.split(line[4:].strip()))
                if values is None or len(values) != 9:
                    self._bad(line)
                    continue
                if head == "Raw:":
                    values = [v * MOTIONCAL_G_PER_COUNT * STANDARD_GRAVITY_MPS2 for v in values[0:3]] + \
                             [np.radians(v * MOTIONCAL_DPS_PER_COUNT) for v in values[3:6]] + \
                             [v * MOTIONCAL_UT_PER_COUNT for v in values[6:9]]
                self.motioncal = True
                rows.append(values[6:9] + values[0:3] + values[3:6])  # reordered: mag, accel, gyro
                motion.append(True)
                continue
            if "=" in line or (":" in line and _KV.match(line)):
                row = self._key_values(line)
                if row is None:
                    self._bad(line)
                else:
                    rows.append(row)
                    motion.append(False)
                continue
            cells = _SPLIT.split(line)
            values = _numbers(cells)
            if values is None:
                if not self._take_header(cells):
                    self._bad(line)
                continue
            if self.header is not None:
                if len(values) <= max(self.header):
                    self._bad(line)
                    continue
                values = [values[i] for i in self.header]
            elif len(values) not in (3, 6, 9):
                self._bad(line)
                continue
            rows.append(values)
            motion.append(False)
        return self._assemble(rows, np.array(motion, dtype=bool))

    def _take_header(self, cells: list[str]) -> bool:
        names = [c.strip() for c in cells if c.strip()]
        keys = [column_key(c) for c in names]
        if self.columns is not None:
            if not all(c in names for c in self.columns):
                return False
            idx = [names.index(c) for c in self.columns]
        else:
            mag = find_columns(keys, "mag")
            if mag is None:
                return False
            idx = mag + (find_columns(keys, "accel") or [])
            gyro = find_columns(keys, "gyro")
            if len(idx) == 6 and gyro is not None:
                idx += gyro
        self.header = idx
        self.header_units = unit_from_header(names[idx[0]])
        return True

    def _key_values(self, line: str) -> list[float] | None:
        pairs = _KV.findall(line)
        if not pairs:
            return None
        keys = [column_key(k) for k, _ in pairs]
        values = _numbers([v for _, v in pairs])
        mag = find_columns(keys, "mag")
        if values is None or mag is None:
            return None
        accel, gyro = find_columns(keys, "accel"), find_columns(keys, "gyro")
        idx = mag + (accel or []) + ((gyro or []) if accel else [])
        return [values[i] for i in idx]

    def _assemble(self, rows: list[list[float]], motioncal: np.ndarray) -> Samples:
        """Rows of 3, 6 or 9 values (mag, accel, gyro), in arrival order -> arrays; NaN-padded where a row has
        fewer. Rows not from MotionCal lines are scaled to m/s^2 and rad/s here."""
        n = len(rows)
        if n == 0:
            return empty_samples(self.units)
        table = np.full((n, 9), np.nan)
        for width in (3, 6, 9):  # one vectorised assignment per row width
            sel = [i for i, r in enumerate(rows) if len(r) == width]
            if sel:
                table[sel, :width] = np.array([rows[i] for i in sel], dtype=np.float64)
        plain = ~motioncal
        if plain.any():
            table[plain, 6:9] *= self.gyro_scale
            table[plain, 3:6] = self._accel_mps2(table[plain, 3:6])
        return Samples(table[:, 0:3], table[:, 3:6], table[:, 6:9], self.units)

    def _accel_mps2(self, accel: np.ndarray) -> np.ndarray:
        """Scale to m/s^2; hold the first samples until their magnitude tells the unit (auto) or agrees with the
        stated one."""
        if self.accel_scale is not None:
            return accel * self.accel_scale
        have = np.isfinite(accel).all(axis=1)
        if have.any():
            self._accel_pending.append(accel[have])
            seen = np.vstack(self._accel_pending)
            if seen.shape[0] >= ACCEL_DETECT_SAMPLES:
                try:
                    self.accel_scale = accel_scale(seen, self.accel_units, "stream")
                except InputError as err:  # not fatal live: the magnetometer-only fit still works
                    self.accel_scale = float("nan")
                    self.notes.append(f"{err} (accelerometer ignored)")
                self._accel_pending = []
                return accel * self.accel_scale
        return np.full_like(accel, np.nan)  # until the unit is known: magnetometer only


def _numbers(cells: list[str]) -> list[float] | None:
    try:
        return [float(c) for c in cells if c != ""]
    except ValueError:
        return None
