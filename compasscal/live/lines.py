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

Time: a CSV header's time column (``t``, ``time``, ``timestamp_us``, ...: the CSV reader's rule,
``io.csv_columns.time_column``), or a key=value line's key of those names (``t=0.01 mx=...``), is carried with each
sample as the line holds it; ``LineParser.seconds`` makes the stream's column seconds as a file's is made (the unit
its name says, else inferred from the spacing, ``io.csv.time_scale``), so that the samples are timed as a replayed
file's are (the lag's measurement and compensation, the gyro's criteria). MotionCal's lines have no time and no
sample counter (MotionCal's serialdata.c reads exactly the nine values; Adafruit's Uni: lines carry the same nine),
nor do positional numbers. A stream without stamps is untimed, said once in a note that names why and what it costs
for the columns the stream has (``untimed_note``). A stamp below the one before it (a file is refused for it) or a
later header or key naming another time column (or none) makes the whole stream untimed from then on, said once
naming the input line (counted from the stream's first line, blank and comment lines included): every sample is
kept, the refit's t_s None (a NaN stamp would drop its row).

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
from ..io.csv import (GYRO_UNITS, accel_scale, column_key, find_columns, time_column, time_evidence,
                      time_scale_and_note, unit_from_header)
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
#: why a kind of line carries no time stamp (the untimed note names the kinds the stream sent)
NO_TIME = {
    "header": "the CSV header names no time column such as t, time or timestamp_us",
    "positional": "positional numbers have no time",
    "empty": "the time column's cells are empty or not numbers",
    "key=value": "the key=value lines have no t or time key",
    "motioncal": "MotionCal's Raw:/Uni: lines hold nine values, accelerometer, gyro and magnetometer, with no time "
                 "and no sample counter",
}
#: what an untimed stream costs with a gyro ...
UNTIMED_COST_GYRO = ("the magnetometer's lag behind the gyro cannot be measured nor compensated and the gyro's "
                     "criteria (the model choice's, the rotation it measures) are not used")
#: ... and without one (no lag is measured without a gyro, timed or not)
UNTIMED_COST_NO_GYRO = ("a stretch recorded in another field cannot be named by its time in a refusal, and the "
                        "residual's structure is judged over 100-row windows rather than 1-s ones (with no gyro, "
                        "no lag is measured either way)")

#: said where the stream's time stops being one axis (the reason first) ...
UNTIMED_FROM_NOW = "the stream is calibrated untimed from then on, every sample kept"
#: ... and what that costs, where the stream has a gyro
UNTIMED_FROM_NOW_GYRO = " (the magnetometer's lag behind the gyro is not measured)"


def untimed_note(kinds: list[str], gyro: bool) -> str:
    """Said once where the samples arrive without time stamps: why (``NO_TIME`` of each kind of line the stream
    sent without one), what it costs for the stream's columns (``gyro``: some row had a gyro reading), and how to
    send them."""
    why = "; ".join(NO_TIME[k] for k in kinds) or "no line held one"
    send = ("send CSV lines with a header naming a t column (seconds) instead" if kinds == ["motioncal"] else
            "send a CSV header with a t column (seconds), or t=... in key=value lines,")
    return (f"the lines carry no time stamps ({why}): the samples are calibrated untimed, so "
            f"{UNTIMED_COST_GYRO if gyro else UNTIMED_COST_NO_GYRO}; {send} to have them")


_SPLIT = re.compile(r"[,;\t ]+")
_KV = re.compile(r"([A-Za-z_][\w.\-\[\]]*)\s*[=:]\s*([-+0-9.eEinfINFaA]+)")


@dataclass
class Samples:
    """A batch of samples, one row each: ``mag`` in ``units``; accelerometer in m/s^2, gyro in rad/s (NaN rows
    where a line had none); ``t_s`` the recording's time of each row where the source has one (NaN where a row has
    none): seconds from a replay, the time column's own unit from text lines (``LineParser.seconds``)."""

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
        self.time_col: int | None = None   # the header's time column (index among its cells), None: untimed
        self.time_name: str | None = None  # its name, as the first header with one gave it
        # the stream's time is not one axis (it went backwards, or a later header named another column): untimed
        # for good, its rows kept (the reason said once in notes)
        self.untimed = False
        self.line_no = 0   # the input's lines so far, blank and comment lines included: what a user finds a line by
        self._last_stamp: float | None = None   # the latest finite stamp, as the line held it (its order is kept)
        self._no_time: dict[str, None] = {}      # the kinds of line that arrived without a stamp (NO_TIME's keys)
        self._gyro_seen = False   # some row had gyro values (nine values): what being untimed costs depends on it
        self._untimed_said = False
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
        """Parse complete lines (without their line ends); return the samples they hold, each with its time stamp
        as the line has it (NaN without one; ``seconds`` makes them seconds)."""
        rows: list[list[float]] = []
        times: list[float] = []
        motion: list[bool] = []  # MotionCal rows are already in uT, m/s^2, rad/s
        for raw in lines:
            self.line_no += 1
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
                times.append(self._stamp(np.nan, "motioncal", True))
                motion.append(True)
                continue
            if "=" in line or (":" in line and _KV.match(line)):
                parsed = self._key_values(line)
                if parsed is None:
                    self._bad(line)
                else:
                    rows.append(parsed[0])
                    times.append(self._stamp(parsed[1], "key=value", len(parsed[0]) == 9))
                    motion.append(False)
                continue
            cells = _SPLIT.split(line)
            values = _numbers(cells)
            if values is None:
                if not self._take_header(cells):
                    self._bad(line)
                continue
            t = np.nan
            if self.header is not None:
                if len(values) <= max(self.header):
                    self._bad(line)
                    continue
                t = values[self.time_col] if self.time_col is not None and self.time_col < len(values) else np.nan
                values = [values[i] for i in self.header]
            elif len(values) not in (3, 6, 9):
                self._bad(line)
                continue
            rows.append(values)
            times.append(self._stamp(t, "positional" if self.header is None else
                                     "header" if self.time_col is None else "empty", len(values) == 9))
            motion.append(False)
        return self._assemble(rows, np.array(motion, dtype=bool), times)

    def _stamp(self, t: float, kind: str, gyro: bool) -> float:
        """A row's stamp ``t`` (NaN: the line had none, a line of ``kind``), its order checked against the stamp
        before it as the line arrives: one below it makes the stream untimed for good, said naming the input line
        (the refit's snapshot numbers rows by kept samples, not by the lines a user can find). ``gyro``: the row has
        gyro values."""
        self._gyro_seen = self._gyro_seen or gyro
        if not np.isfinite(t):
            self._no_time.setdefault(kind)
            return t
        if self.untimed:
            return t
        if self._last_stamp is not None and t < self._last_stamp:
            self._say(f"the lines: time goes backwards at input line {self.line_no} ({self.time_name} "
                      f"{self._last_stamp:.9g}, then {t:.9g}, as the lines hold them); {self._from_now(gyro)}")
            self.untimed = True
        self._last_stamp = t
        return t

    def restart_time_order(self) -> None:
        """Forget the latest stamp (the live session was reset: its rows are forgotten, so the stamps that follow
        are compared only with each other); a stream already untimed stays so."""
        self._last_stamp = None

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
        time_col = time_column(keys)
        self.time_col = self._time_named(None if time_col is None else names[time_col], "header", time_col,
                                         len(idx) == 9)
        return True

    def _time_named(self, name: str | None, where: str, col: int | None, gyro: bool) -> int | None:
        """``col`` (a header's time column, or a key=value line's time key), None where ``name`` is not the stream's
        time column: one column, one unit, so the stamps of another (or of none, in a header) are not the same time
        axis -- the stream untimed from then on, said once (``gyro``: the header or line names gyro values)."""
        if self.time_name is not None and name != self.time_name and (name is not None or where == "header"):
            self._say(f"a later {where} names the time column {name!r}, not {self.time_name!r}: "
                      f"{self._from_now(gyro)}")
            self.untimed = True
            return None
        self.time_name = self.time_name or name
        return col

    def seconds(self, t: np.ndarray | None) -> np.ndarray | None:
        """The stream's time column ``t`` (as the lines held it, NaN where a row had none) in seconds, as a file's
        column is read (``io.csv.time_scale``: the unit its name says, else inferred from the spacing); None where no
        row has a usable stamp, and for good once a stamp fell below the one before it or a later header or key named
        another time column (``_stamp``, ``_time_named``): the whole stream untimed, every row kept. What this finds
        (no time, an inferred unit) is said once in ``notes``."""
        if self.untimed:
            return None
        finite = np.isfinite(t) if t is not None else None
        if t is None or finite is None or not finite.any():
            self._say_untimed()
            return None
        evidence = time_evidence(t)
        if evidence.n_finite < 2:   # one sample: nothing to tell yet
            return None
        if not evidence.span > 0:
            self._say(f"column {self.time_name!r} is constant, not a time axis; it is ignored")
            self._say_untimed()
            return None
        scale, inferred = time_scale_and_note(evidence, self.time_name or "t")
        if inferred:
            self._say(inferred)
        return t * scale if scale != 1.0 else t.copy()   # (in order: ``_stamp`` checked each as it arrived)

    def _from_now(self, gyro: bool) -> str:
        """UNTIMED_FROM_NOW, with what it costs where the stream has a gyro (this row's, or one before)."""
        return UNTIMED_FROM_NOW + (UNTIMED_FROM_NOW_GYRO if gyro or self._gyro_seen else "")

    def _say_untimed(self) -> None:
        if not self._untimed_said:   # once: the kinds and columns seen so far (a later gyro does not say it again)
            self._untimed_said = True
            self._say(untimed_note(list(self._no_time), self._gyro_seen))

    def _say(self, note: str) -> None:
        if note not in self.notes:
            self.notes.append(note)

    def _key_values(self, line: str) -> tuple[list[float], float] | None:
        """(mag[, accel[, gyro]] values, the line's time stamp or NaN) of a key=value line; its time key found as a
        CSV header's time column is (``time_column``)."""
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
        col = time_column(keys)
        if col is not None:
            col = self._time_named(pairs[col][0], "key", col, len(idx) == 9)
        return [values[i] for i in idx], (np.nan if col is None else values[col])

    def _assemble(self, rows: list[list[float]], motioncal: np.ndarray, times: list[float]) -> Samples:
        """Rows of 3, 6 or 9 values (mag, accel, gyro), in arrival order -> arrays; NaN-padded where a row has
        fewer. Rows not from MotionCal lines are scaled to m/s^2 and rad/s here; ``times`` as the lines hold them."""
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
        return Samples(table[:, 0:3], table[:, 3:6], table[:, 6:9], self.units, np.array(times, dtype=np.float64))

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
