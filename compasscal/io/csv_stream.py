"""Large CSV recordings, read in blocks: memory stays flat however long the file.

A plain numeric CSV (one header row, ``,`` ``;`` or tab between cells, numbers or empty cells) is parsed block by
block (``BLOCK_BYTES`` at a time, on pyarrow's threads: ``iter_blocks``); only the columns used are converted. Anything
else -- quotes, comments after the header, a ragged row, a cell that is not a number, text that is not ASCII --
makes these functions return None (or raise ``NotPlain``), and the caller reads the file with the whole-file reader
of ``compasscal.io.csv``, which gives the exact result or the exact error message. None is never a verdict on the
file.

Two uses:

* ``read_csv_streamed``: the whole recording as one ``Recording``, optionally thinned to at most ``max_samples``
  rows (``thin_recording`` explains the selection), without ever holding the file's text;
* ``iter_csv_recordings``: one ``Recording`` per block, all read with the units, accelerometer scale and time unit
  decided on the first block (``compasscal apply`` streams through these).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, replace
from typing import Iterator

import numpy as np

from ..core.memory import release_memory
from ..data.recording import Recording, time_order_error
from ..core.units import STANDARD_GRAVITY_MPS2
# thin_recording, THINNED, thinning_keys: public here too (the thinned read's rows are thin_recording's)
from .thinning import THINNED, _keep, _mark_thinned, _Repeats, thin_recording, thinning_keys, thinning_level
from .csv import (_HEADING, LARGE_VALUE, LARGE_VALUE_DIGITS, TimeEvidence, _assemble, _select_columns,
                  column_key, plain_header, time_column, time_scale, unreadable_magnetometer_axis)
from .csv_lines import data_row_line

#: files at least this large are read block by block (below it the whole-file reader is as fast and as lean)
STREAM_MIN_BYTES = 32 << 20
#: bytes of CSV text parsed at a time: ~27,000 rows of an 11-column recording (4 MiB: the same speed as 16 MiB,
#: 80 MiB less peak memory, measured on 1e6 rows)
BLOCK_BYTES = 4 << 20
#: the header must lie in the file's first this many bytes (comment lines before it included)
_HEAD_BYTES = 1 << 20


class NotPlain(Exception):
    """The file needs the careful whole-file parser (raised inside the block reader, never to the user)."""


@dataclass(frozen=True)
class CsvLayout:
    """Where a plain CSV's header is and which of its columns hold what."""

    path: str
    header: list[str]
    keys: list[str]
    selected: dict[str, list[int] | None]
    delimiter: str
    #: byte offset of the first row after the header
    body_offset: int
    time_col: int | None
    heading_col: int | None

    @property
    def read_cols(self) -> list[int]:
        """The columns converted to numbers: magnetometer, accelerometer, gyro, time, reference heading."""
        cols = [c for idx in self.selected.values() for c in (idx or [])]
        cols += [c for c in (self.time_col, self.heading_col) if c is not None]
        return sorted(set(cols))


def csv_layout(path: str | os.PathLike, columns: str | None = None) -> CsvLayout | None:
    """The layout of a plain CSV, or None when the careful parser must read it (see the module's docstring).
    InputError when the header lacks the magnetometer (or the ``columns`` named), as the whole-file reader says."""
    with open(path, "rb") as handle:
        head = handle.read(_HEAD_BYTES)
    pos = 3 if head.startswith(b"\xef\xbb\xbf") else 0
    while True:  # the header: the first line that is neither blank nor a comment
        end = head.find(b"\n", pos)
        if end < 0:
            return None
        line = head[pos:end]
        if line.strip() and not line.lstrip().startswith(b"#"):
            break
        pos = end + 1
    line = line[:-1] if line.endswith(b"\r") else line
    if not line.isascii() or any(ch in line for ch in b'"#\r\x00\x0b\x0c\x1c\x1d\x1e'):
        return None
    plain = plain_header(line.decode("ascii"))
    if plain is None:
        return None
    delimiter, header = plain
    keys = [column_key(h) for h in header]
    selected = _select_columns(header, keys, columns, path)
    heading_name = next((n for n in _HEADING if n in keys), None)
    return CsvLayout(str(path), header, keys, selected, delimiter, end + 1, time_column(keys),
                     None if heading_name is None else keys.index(heading_name))


def iter_blocks(layout: CsvLayout, block_bytes: int = BLOCK_BYTES) -> Iterator[dict[int, np.ndarray]]:
    """The used columns of successive blocks of rows, float64, empty cells as NaN. Raises NotPlain on anything the
    careful parser must judge (a cell that is not a number, a ragged row, a row of empty cells: where all have one).

    The file is read ``block_bytes`` at a time, cut after its last line break, and each piece parsed by
    ``pyarrow.csv.read_csv``: pyarrow's own streaming reader reads far ahead of what it returns (RSS ~700 MB on a
    1.5 GB file), this holds one piece."""
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv

        from .arrow_input import read_owned   # (arrow_input's docstring)
    except ImportError:  # the whole-file reader does without
        raise NotPlain("pyarrow is not installed") from None
    cols = layout.read_cols
    names = [f"c{i}" for i in range(len(layout.header))]
    # 1 MiB blocks of each piece, parsed on pyarrow's threads: one 4 MiB block on one thread took ~20 % more CPU
    # and all the wall time (issue 23)
    read = pacsv.ReadOptions(use_threads=True, block_size=1 << 20, column_names=names)
    # no quoting: a quoted cell is not a number and goes to the careful parser, like every other oddity
    parse = pacsv.ParseOptions(delimiter=layout.delimiter, quote_char=False, ignore_empty_lines=True)
    convert = pacsv.ConvertOptions(include_columns=[names[c] for c in cols],
                                   column_types={names[c]: pa.float64() for c in cols}, null_values=[""],
                                   strings_can_be_null=False, quoted_strings_can_be_null=False)
    # the C library's allocator, whose freed blocks compasscal.core.memory.release_memory returns (pyarrow's default pool keeps them)
    pool = pa.system_memory_pool()
    # unbuffered: each piece is read from the file straight into pyarrow's memory (read_owned), no copy
    with open(layout.path, "rb", buffering=0) as handle:
        handle.seek(layout.body_offset)
        rest = b""
        while True:
            # the piece: the last one's unfinished line, then block_bytes more of the file (or what is left)
            data, size = read_owned(handle, rest, block_bytes, pool)
            if size == 0:
                return
            at_end = size == len(rest)   # nothing more in the file: the last line needs no line break
            cut = size if at_end else _after_last_newline(data, size)
            if cut == 0:  # no line break yet: read on
                rest = data.slice(0, size).to_pybytes()
                continue
            rest = data.slice(cut, size - cut).to_pybytes()
            try:  # the piece in pyarrow's own memory: a Python buffer released on an Arrow thread at exit aborts
                table = pacsv.read_csv(data.slice(0, cut), read_options=read,
                                       parse_options=parse, convert_options=convert, memory_pool=pool)
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
                raise NotPlain(str(exc)) from None
            del data
            if table.num_rows == 0:
                continue
            block = {c: _float64(table.column(j)) for j, c in enumerate(cols)}
            if all(table.column(j).null_count for j in range(len(cols))) and \
                    np.logical_and.reduce([np.isnan(v) for v in block.values()]).any():
                raise NotPlain("a row without any value (dropped by the careful parser, not counted as NaN)")
            del table
            yield block


def _after_last_newline(data, size: int) -> int:
    """The offset just after the last line break among the first ``size`` bytes of pyarrow buffer ``data`` (0: none),
    looked for from the end, 64 KiB at a time (a row is far shorter)."""
    end = size
    while end > 0:
        start = max(0, end - (1 << 16))
        found = data.slice(start, end - start).to_pybytes().rfind(b"\n")
        if found >= 0:
            return start + found + 1
        end = start
    return 0


def _float64(column) -> np.ndarray:
    """A float64 pyarrow column as numpy, nulls as NaN, read from its buffers: pyarrow's own to_numpy imports
    pandas (~50 MiB and ~0.4 s), which nothing here needs. One chunk without nulls: a read-only view, no copy."""
    if column.num_chunks == 1 and not column.null_count:
        return np.frombuffer(column.chunk(0).buffers()[1], np.float64, len(column), 8 * column.chunk(0).offset)
    out = np.empty(len(column))
    start = 0
    for chunk in column.chunks:
        n = len(chunk)
        validity, data = chunk.buffers()[:2]
        out[start:start + n] = np.frombuffer(data, dtype=np.float64, count=n, offset=8 * chunk.offset)
        if chunk.null_count:
            bits = np.unpackbits(np.frombuffer(validity, dtype=np.uint8), bitorder="little")
            out[start:start + n][bits[chunk.offset:chunk.offset + n] == 0] = np.nan
        start += n
    return out


def _arrow_float64(values: np.ndarray):
    """The reverse: a pyarrow float64 array, NaN as null (pa.array(..., from_pandas=True) would import pandas)."""
    import pyarrow as pa

    values = np.ascontiguousarray(values, dtype=np.float64)
    missing = np.isnan(values)
    if not missing.any():
        return pa.Array.from_buffers(pa.float64(), values.size, [None, pa.py_buffer(values)])
    validity = pa.py_buffer(np.packbits(~missing, bitorder="little"))
    return pa.Array.from_buffers(pa.float64(), values.size, [validity, pa.py_buffer(values)],
                                 null_count=int(missing.sum()))


# ------------------------------------------------------------------------------------------ whole recordings
def read_csv_streamed(path: str | os.PathLike, *, columns: str | None = None, units: str | None = None,
                      accel_units: str = "auto", gyro_units: str = "rad/s", max_samples: int | None = None,
                      block_bytes: int = BLOCK_BYTES) -> Recording | None:
    """``compasscal.io.read_csv``'s result for a plain CSV, read block by block (None: use ``read_csv``).

    With ``max_samples`` the recording is thinned while it is read, to what ``thin_recording`` would keep of the
    whole recording (the same rows); time-unit inference and the "constant time" check use every row.
    """
    layout = csv_layout(path, columns)
    if layout is None:
        return None
    cols = layout.read_cols
    mag_cols = layout.selected["mag"]
    assert mag_cols is not None  # a layout always has the magnetometer's columns
    kept: list[dict[int, np.ndarray]] = []
    kept_keys: list[np.ndarray] = []
    level, rows = 0, 0
    time = _TimeSummary()
    runs = _Repeats()
    try:
        for block in iter_blocks(layout, block_bytes):
            n = block[cols[0]].shape[0]
            if layout.time_col is not None:   # every row, before thinning: the time order too
                time.add(block[layout.time_col], rows)
            kept.append(block)
            if max_samples is not None and rows + n > max_samples:
                # thinning starts: the keys and repeat runs of the rows so far, block by block (a file of at most
                # max_samples rows never needs them: 0.06 s of CPU at 1e6 rows, issue 23)
                start = rows - sum(len(b[cols[0]]) for b in kept[len(kept_keys):-1])
                for b in kept[len(kept_keys):]:
                    mag = np.column_stack([b[c] for c in mag_cols])
                    runs.add(mag)
                    keys, start = thinning_keys(mag, start), start + mag.shape[0]
                    keep = _keep(keys, level)
                    kept[len(kept_keys)] = {c: v[keep] for c, v in b.items()}
                    kept_keys.append(keys[keep])
                total = sum(k.size for k in kept_keys)
                if total > max_samples:  # raise the level: keep the subset the higher level keeps
                    level = max(level, thinning_level(np.concatenate(kept_keys), max_samples))
                    masks = [_keep(k, level) for k in kept_keys]
                    kept = [{c: v[m] for c, v in b.items()} for b, m in zip(kept, masks)]
                    kept_keys = [k[m] for k, m in zip(kept_keys, masks)]
            rows += n
    except NotPlain:
        return None
    if rows == 0:
        return None  # "a header but no data rows": the careful parser's message
    if time.backwards is not None:   # read_recording's refusal, of a row thinning may have left out
        assert layout.time_col is not None  # only a time column goes backwards
        row, earlier, later = time.backwards
        with warnings.catch_warnings():  # the unit's warning comes with a recording, not with its refusal
            warnings.simplefilter("ignore")
            scale = time_scale(time.evidence(), layout.header[layout.time_col], path)
        raise time_order_error(str(path), data_row_line(path, row), earlier * scale, later * scale)
    # the recording's arrays, filled block by block, each block freed once copied: peak = recording + one block
    groups = [tuple(idx) for idx in layout.selected.values() if idx]
    groups += [(c,) for c in (layout.time_col, layout.heading_col) if c is not None]
    total = sum(len(b[cols[0]]) for b in kept)
    built = {g: np.empty((total, len(g))) for g in groups}
    start = 0
    for i, block in enumerate(kept):
        n = len(block[cols[0]])
        for g in groups:
            for j, c in enumerate(g):
                built[g][start:start + n, j] = block[c]
        kept[i] = {}  # freed once copied
        start += n
    del kept, block

    def column_block(idx: list[int]) -> np.ndarray:
        return built[tuple(idx)]

    unreadable_magnetometer_axis(built[tuple(mag_cols)], [layout.header[i] for i in mag_cols], path)  # as read_csv
    rec = _assemble(path, layout.header, layout.selected, layout.keys, column_block, units, accel_units,
                    gyro_units, time.evidence())
    built.clear()
    release_memory()  # ~110 MiB of freed blocks after 1e6 rows, on top of which the fit would run
    return _mark_thinned(rec, rows, runs.longest)


class _TimeSummary:
    """A time column's TimeEvidence gathered block by block: its span and (a fair sample of) its spacings; and
    the first time stamp below the finite one before it (``require_time_order``'s rule, on every row)."""

    #: at most this many spacings are kept from each block (their median decides the time unit)
    STEPS_PER_BLOCK = 10_000

    def __init__(self) -> None:
        self.n_finite, self.low, self.high = 0, math.inf, -math.inf
        self.last: float | None = None
        self.steps: list[np.ndarray] = []
        #: (data row, 0-based, the stamp before it, its stamp), as written (not yet in seconds); None: in order
        self.backwards: tuple[int, float, float] | None = None

    def add(self, t: np.ndarray, first_row: int) -> None:
        """``t``: the block's time cells, its first being data row ``first_row`` (0-based)."""
        finite = t[np.isfinite(t)]
        if not finite.size:
            return
        self.n_finite += finite.size
        self.low, self.high = min(self.low, float(finite.min())), max(self.high, float(finite.max()))
        steps = np.diff(finite if self.last is None else np.concatenate(([self.last], finite)))
        if self.backwards is None and steps.size and steps.min() < 0:
            k = int(np.argmax(steps < 0))                 # stamps k, k + 1 of [last, *finite] (or of finite)
            later = k + (0 if self.last is not None else 1)  # its index in finite
            earlier = finite[later - 1] if later else self.last
            assert earlier is not None  # the first finite stamp of the file has none before it
            self.backwards = (first_row + int(np.flatnonzero(np.isfinite(t))[later]), float(earlier),
                              float(finite[later]))
        steps = steps[steps > 0]
        self.steps.append(steps[::max(1, steps.size // self.STEPS_PER_BLOCK)])
        self.last = float(finite[-1])

    def evidence(self) -> TimeEvidence:
        steps = np.concatenate(self.steps) if self.steps else np.empty(0)
        return TimeEvidence(self.n_finite, self.high - self.low if self.n_finite else 0.0, steps)


# ------------------------------------------------------------------------------------------ block recordings
def iter_csv_recordings(path: str | os.PathLike, *, columns: str | None = None, units: str | None = None,
                        accel_units: str = "auto", gyro_units: str = "rad/s", block_bytes: int = BLOCK_BYTES,
                        reference_heading: bool = True) -> Iterator[Recording] | None:
    """One Recording per block of a plain CSV (None: not plain from its header on, read it whole).

    The magnetometer unit, the accelerometer's scale (``accel_units="auto"``) and the time column's unit are
    decided on the first FIRST_ROWS rows (the first Recording) and kept for all. Those rows raise NotPlain when
    they cannot decide them as the whole file would: no finite accelerometer or gyro value, or a constant time
    column. A later block that needs the careful parser raises NotPlain too; the caller then starts over with
    the whole-file reader. ``reference_heading=False``: a reference heading column is not even converted.
    """
    layout = csv_layout(path, columns)
    if layout is None:
        return None
    if not reference_heading:  # not converted at all (``compasscal apply`` writes none)
        layout = replace(layout, heading_col=None)
    return _block_recordings(layout, units, accel_units, gyro_units, block_bytes)


#: the units and scales of a streamed recording are decided on its first this many rows (or all, if fewer)
FIRST_ROWS = 20_000


def _block_recordings(layout: CsvLayout, units, accel_units, gyro_units, block_bytes) -> Iterator[Recording]:
    first: Recording | None = None
    factors: dict[str, float] = {}
    pending: list[dict[int, np.ndarray]] = []
    for block in iter_blocks(layout, block_bytes):
        if first is None:
            pending.append(block)
            if sum(len(b[layout.read_cols[0]]) for b in pending) < FIRST_ROWS:
                continue
            block = _joined(pending)
            first = _first_block(layout, block, units, accel_units, gyro_units)
            factors = _factors(layout, block, first)
            yield first
            continue
        yield _block(layout, block, first, factors)
    if first is None:
        if not pending:
            raise NotPlain("no data rows")
        yield _first_block(layout, _joined(pending), units, accel_units, gyro_units)


def _joined(blocks: list[dict[int, np.ndarray]]) -> dict[int, np.ndarray]:
    return {c: np.concatenate([b[c] for b in blocks]) for c in blocks[0]}


def _first_block(layout: CsvLayout, block, units, accel_units, gyro_units) -> Recording:
    for quantity in ("accel", "gyro"):
        idx = layout.selected.get(quantity)
        if idx and np.isnan(np.column_stack([block[c] for c in idx])).all():
            raise NotPlain(f"no {quantity} value in the first block: only the whole file tells whether it has one")
    # a heading column left unread (reference_heading=False) must not be found by its name either
    keys = layout.keys if layout.heading_col is not None else ["" if k in _HEADING else k for k in layout.keys]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec = _assemble(layout.path, layout.header, layout.selected, keys,
                        lambda idx: np.column_stack([block[c] for c in idx]), units, accel_units, gyro_units)
    if layout.time_col is not None and rec.t_s is None:
        raise NotPlain("a constant time column in the first block")
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return rec


def _factors(layout: CsvLayout, block, first: Recording) -> dict[str, float]:
    """The scale factors the first block was read with (accelerometer g or m/s^2, gyro deg/s or rad/s, the time
    unit), so that every block is read alike."""
    out: dict[str, float] = {}
    for name, scaled, raw_cols in (("accel", first.accel_mps2, layout.selected.get("accel")),
                                   ("gyro", first.gyro_rad_s, layout.selected.get("gyro")),
                                   ("time", first.t_s, [layout.time_col])):
        if scaled is None or raw_cols is None:
            continue
        raw = np.column_stack([block[c] for c in raw_cols]).reshape(scaled.shape)
        usable = np.isfinite(raw) & (raw != 0)
        ratio = float(np.median(scaled[usable] / raw[usable])) if usable.any() else 1.0
        # the factor is one of a few constants; snapped to it, a block is scaled bit for bit like the first
        out[name] = min(_KNOWN_FACTORS, key=lambda f: abs(f - ratio) / f)
    return out


#: what _assemble multiplies a column by: 1, g, deg -> rad, ms/us/ns -> s
_KNOWN_FACTORS = (1.0, STANDARD_GRAVITY_MPS2, math.pi / 180.0, 1e-3, 1e-6, 1e-9)


def _block(layout: CsvLayout, block, first: Recording, factors: dict[str, float]) -> Recording:
    def take(idx, factor=1.0):
        values = np.column_stack([block[c] for c in idx])
        return values if factor == 1.0 else values * factor

    accel = take(layout.selected["accel"], factors["accel"]) if "accel" in factors else None
    gyro = take(layout.selected["gyro"], factors["gyro"]) if "gyro" in factors else None
    t = take([layout.time_col], factors["time"])[:, 0] if "time" in factors else None
    heading = block[layout.heading_col] if first.reference_heading_deg is not None else None
    return Recording(mag=take(layout.selected["mag"]), units=first.units, t_s=t, accel_mps2=accel, gyro_rad_s=gyro,
                     reference_heading_deg=heading, source=first.source, metadata=dict(first.metadata))


# --------------------------------------------------------------------------------------------------- writing
class CsvBlockWriter:
    """Named float columns written to a text handle block by block (pyarrow's C++ CSV writer, through the
    handle's binary buffer).

    Each value is rounded to ``precision`` significant digits (``LARGE_VALUE_DIGITS`` from ``LARGE_VALUE`` on, so
    that a Unix time of 1.7e9 s still resolves 10 us) and written in its shortest form; NaN is an empty cell. The
    rounding depends on the value only, so the text is the same however the rows are split into blocks.
    """

    def __init__(self, handle, names: list[str], *, precision: int = 9) -> None:
        self._handle, self._names, self._precision = handle, list(names), precision
        try:  # numbers need no quotes, and without the check for them pyarrow writes a third faster
            import pyarrow.csv as pacsv
            self._options = pacsv.WriteOptions(include_header=False, quoting_style="none")
        except ImportError:  # no pyarrow (the 'fast' extra) in the core install: Python writes the same values
            self._options = None
        handle.write(",".join(self._names) + "\n")

    def write(self, columns: dict[str, np.ndarray]) -> None:
        if self._options is None:
            # the shortest round-trip text ("1" for 1.0, "" for NaN): pyarrow's values, not always its spelling
            cells = [["" if v != v else repr(v).removesuffix(".0") for v in
                      significant(np.asarray(columns[n], np.float64), self._precision).tolist()] for n in self._names]
            self._handle.write("".join(",".join(row) + "\n" for row in zip(*cells)))
            return
        import pyarrow as pa
        import pyarrow.csv as pacsv

        arrays = []
        for name in self._names:
            values = significant(np.asarray(columns[name], dtype=np.float64), self._precision)
            arrays.append(_arrow_float64(values))  # NaN -> null -> an empty cell
        sink = pa.BufferOutputStream()
        pacsv.write_csv(pa.Table.from_arrays(arrays, names=self._names), sink, self._options)
        self._handle.flush()  # what the text layer holds goes first
        self._handle.buffer.write(sink.getvalue())


def significant(values: np.ndarray, precision: int) -> np.ndarray:
    """``values`` rounded to ``precision`` significant digits (``LARGE_VALUE_DIGITS`` for |value| >=
    ``LARGE_VALUE``), vectorised; 0, NaN, inf and values too small to scale stay as they are."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        size = np.abs(values)
        decimals = np.where(size >= LARGE_VALUE, LARGE_VALUE_DIGITS - 1, precision - 1) - np.floor(np.log10(size))
        ok = np.abs(decimals) <= 300  # False for 0 (log10 = -inf) and NaN
        decimals = np.where(ok, decimals, 0.0).astype(np.int64)
        power = _POWERS_OF_TEN[np.abs(decimals)]
        up = decimals >= 0
        # dividing by an exact power of ten (not multiplying by its inexact inverse) gives the double nearest the
        # rounded decimal, which pyarrow then writes in at most `digits` digits
        scaled = np.where(up, values * power, values / power)
        np.rint(scaled, out=scaled)
        rounded = np.where(up, scaled / power, scaled * power)
    return np.where(ok, rounded, values)


_POWERS_OF_TEN = 10.0 ** np.arange(0, 309)


__all__ = ["STREAM_MIN_BYTES", "BLOCK_BYTES", "THINNED", "NotPlain", "CsvLayout", "csv_layout", "iter_blocks",
           "thinning_keys", "thinning_level", "thin_recording", "read_csv_streamed", "iter_csv_recordings",
           "CsvBlockWriter", "significant"]
