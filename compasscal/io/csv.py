"""CSV recordings: a header row, columns found by name (mx,my,mz / mag_x / magX / Mx ...) or named explicitly.

Non-numeric cells are refused with their row and column; empty cells and NaN/inf become NaN and are dropped and
counted later by ``compasscal.data.preprocess``.
"""

from __future__ import annotations

import csv
import io
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.arrays import median
from ..core.errors import InputError
from ..data.recording import Recording
from ..core.units import STANDARD_GRAVITY_MPS2, normalise_unit
from .csv_checks import _is_number, not_a_number_hint, unreadable_magnetometer_axis
from .csv_lines import data_row_line
from .table_write import LARGE_VALUE, LARGE_VALUE_DIGITS, write_table  # noqa: F401  (public here too)
# the column naming, public here too (``from compasscal.io.csv import column_key, find_columns, ...``)
from .csv_columns import (_AXES, _HEADING, _PATTERNS, _TIME, _UNIT_SUFFIX, _say_which, _select_columns,  # noqa: F401
                          column_key, find_columns, time_column, unit_from_header)

ACCEL_UNITS = ("auto", "g", "mps2")
GYRO_UNITS = ("rad/s", "deg/s")


def _time_scale(name: str) -> float:
    """Seconds per unit of a time column, from its header as written ("time_us", "TimeUS", "t [ms]", "t")."""
    squashed = re.sub(r"[\s_\-.\[\]()]", "", name.strip().lower())
    for suffixes, scale in ((("us", "usec", "microseconds"), 1e-6), (("ms", "msec", "milliseconds"), 1e-3),
                            (("ns", "nsec", "nanoseconds"), 1e-9)):
        if squashed.endswith(suffixes) and squashed not in ("ts", "times"):
            return scale
    return 1.0


#: sampling rates a magnetometer recording can have (Hz): a time column whose spacing means another rate in the unit
#: its header implies is in another unit
PLAUSIBLE_RATE_HZ = (0.2, 20000.0)
#: the unit of a time column is inferred only from this many sample spacings (two samples prove nothing)
MIN_STEPS_TO_INFER = 10
_TIME_UNITS = ((1.0, "seconds"), (1e-3, "milliseconds"), (1e-6, "microseconds"), (1e-9, "nanoseconds"))


def time_evidence(values: np.ndarray) -> TimeEvidence:
    """What the unit inference needs from a (whole) time column."""
    finite = values[np.isfinite(values)]
    steps = np.diff(finite)
    return TimeEvidence(finite.size, float(np.ptp(finite)) if finite.size else 0.0, steps[steps > 0])


@dataclass(frozen=True)
class TimeEvidence:
    """A time column summarised for ``_time_seconds``: a block-wise reader gathers it without the whole column."""

    n_finite: int
    span: float
    #: the positive spacings between consecutive finite values (all of them, or a fair sample)
    steps: np.ndarray


def _time_seconds(values: np.ndarray, name: str, path, evidence: TimeEvidence | None = None) -> np.ndarray | None:
    """A time column in seconds, or None (with a warning) when it cannot be a time axis (constant, no finite
    value). Without a unit in its header the unit is inferred from the sample spacing: the first of s, ms, us, ns
    in which the median spacing is a plausible sampling rate (a ``timestamp`` in microseconds read as seconds would
    claim one sample every few hours), with a warning naming the unit taken. ``evidence``: the whole column's
    summary when ``values`` are only some of its rows (a thinned read)."""
    evidence = time_evidence(values) if evidence is None else evidence
    if evidence.n_finite < 2 or not evidence.span > 0:
        warnings.warn(f"{Path(path).name}: column {name!r} is constant or empty, not a time axis; it is ignored",
                      stacklevel=4)
        return None
    scale = time_scale(evidence, name, path)
    return values if scale == 1.0 else values * scale


def time_scale(evidence: TimeEvidence, name: str, path) -> float:
    """Seconds per unit of a time column: from its header, else inferred from the spacing (see _time_seconds), with
    a warning naming the unit inferred."""
    scale, inferred = time_scale_and_note(evidence, name)
    if inferred:
        warnings.warn(f"{Path(path).name}: {inferred}", stacklevel=5)
    return scale


def time_scale_and_note(evidence: TimeEvidence, name: str) -> tuple[float, str | None]:
    """``time_scale``'s (seconds per unit, what to say of a unit inferred from the spacing, else None), for a reader
    that says it its own way (``compasscal live``'s text lines: a note, not a warning from its thread)."""
    scale = _time_scale(name)
    steps = evidence.steps
    if scale == 1.0 and not _says_seconds(name) and steps.size >= MIN_STEPS_TO_INFER:
        spacing = median(steps)
        for factor, unit in _TIME_UNITS:
            if PLAUSIBLE_RATE_HZ[0] <= 1.0 / (spacing * factor) <= PLAUSIBLE_RATE_HZ[1]:
                if factor != 1.0:
                    return factor, (f"column {name!r} read as {unit} (its median spacing {spacing:g} would be "
                                    f"{1.0 / spacing:.3g} Hz in seconds, {1.0 / (spacing * factor):.3g} Hz in {unit}); "
                                    f"name the column e.g. {name}_s or {name}_us to say which")
                return factor, None
    return scale, None


#: Recording.metadata key of a time column that is a sample index, not a time (``TIME_IS_SAMPLE_INDEX``): read as
#: seconds all the same (1 Hz), so that every step runs on it, but a text naming its values says "samples", not "s"
TIME_UNIT = "time_unit"
TIME_IS_SAMPLE_INDEX = "sample"


def is_sample_index(values: np.ndarray, name: str, evidence: TimeEvidence) -> bool:
    """A time column that counts samples: no unit in its name (a named one is a time) and whole numbers one apart
    (ckexplorer's t: 0, 1, 2, ..., its README: "no timestamps"), judged on the median of at least MIN_STEPS_TO_INFER
    spacings, as the unit is."""
    if _time_scale(name) != 1.0 or _says_seconds(name) or evidence.steps.size < MIN_STEPS_TO_INFER:
        return False
    finite = values[np.isfinite(values)]
    return median(evidence.steps) == 1.0 and bool(np.all(finite == np.round(finite)))


def _says_seconds(name: str) -> bool:
    """The header names seconds explicitly ("t_s", "time [s]", "time_sec")."""
    return re.search(r"([_\s\-]s|\[s\]|\(s\)|sec|seconds)$", name.strip().lower()) is not None


def _read_text(path: str | os.PathLike) -> str:
    return _decode(_read_bytes(path), path)


def _read_bytes(path: str | os.PathLike) -> bytes:
    """The file's bytes, refused when it is missing, a directory, empty or binary (the fast reader parses these
    bytes as they are: no decoded copy and no re-encoded one of a 50 MB flight log, issue 23)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a CSV recording")
    raw = path.read_bytes()
    if not raw or raw.isspace():  # = not raw.strip(), without copying the file
        raise InputError(f"{path}: the file is empty; record some samples first")
    if b"\x00" in raw[:4096]:
        raise InputError(f"{path}: looks like a binary file, not CSV (if it is a log, check its format)")
    return raw


def _decode(raw: bytes, path) -> str:
    """The text of ``_read_bytes``, for the careful parser (a byte-order mark dropped)."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not UTF-8 text; save the recording as a plain CSV") from None


def read_csv(path: str | os.PathLike, *, columns: str | None = None, units: str | None = None,
             accel_units: str = "auto", gyro_units: str = "rad/s") -> Recording:
    """Read a CSV recording.

    ``columns``: "mx,my,mz" or "mx,my,mz,ax,ay,az" or "mx,my,mz,ax,ay,az,gx,gy,gz" naming the header columns to use
    (otherwise found by name). ``units``: the magnetometer's unit (counts, uT, nT, gauss, mgauss); when None a
    ``units`` hint in the header (e.g. ``mx_uT``) is used, else "counts". ``accel_units``: g, mps2 or auto (from the
    median magnitude). Gyro in rad/s unless ``gyro_units="deg/s"``.
    """
    raw = _read_bytes(path)
    fast = _read_numeric_fast(raw, path, columns)
    if fast is not None:
        header, selected, keys, column_block = fast
    else:
        header, selected, keys, column_block = _parse_careful(_decode(raw, path), path, columns)
    rec = _assemble(path, header, selected, keys, column_block, units, accel_units, gyro_units)
    unreadable_magnetometer_axis(rec.mag, [header[i] for i in selected["mag"]], path)
    return rec


#: characters that send a file to the careful parser: quotes, comment marks, NUL, and the control characters on
#: which ``str.splitlines`` (used by the careful parser) splits lines
_SLOW_CHARS = ('"', "#", "\x00", "\x0b", "\x0c", "\x1c", "\x1d", "\x1e", "\r")
_SLOW_BYTES = tuple(c.encode("ascii") for c in _SLOW_CHARS)
_BOM = b"\xef\xbb\xbf"


def _read_numeric_fast(text: bytes | str, path, columns: str | None, *, every_column: bool = False):
    """Vectorised parse of a plain numeric CSV (numpy's C reader on the used columns), or None when the file needs
    the careful parser: quotes, comments or control characters, non-ASCII text, a ragged row, blank-only cells, a
    cell numpy does not read exactly as ``float`` would (numpy accepts a subset of what ``float`` does, bit-exactly),
    any error. None is never a verdict on the file: the careful parser then reads it from scratch and produces the
    exact result or error message. Same arrays either way: empty cells -> NaN. ``text``: the file's bytes
    (``_read_bytes``; a UTF-8 byte-order mark is skipped) or its decoded text."""
    try:
        return _numeric_fast(text, path, columns, every_column)
    except (InputError, ValueError, csv.Error, IndexError, UnicodeError):
        return None


def _numeric_fast(text: bytes | str, path, columns: str | None, every_column: bool = False):
    if isinstance(text, str):
        if not text.isascii():
            return None
        data = text.encode("ascii")
    else:
        data = text[len(_BOM):] if text.startswith(_BOM) else text
        if not data.isascii():
            return None
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n")
    if any(ch in data for ch in _SLOW_BYTES[2:]):
        return None
    # header: the first line that is neither blank nor a comment ('#' is allowed only before it)
    pos = 0
    for _ in range(1000):
        end = data.find(b"\n", pos)
        line = (data[pos:] if end < 0 else data[pos:end]).decode("ascii")
        if line.strip() and not line.lstrip().startswith("#"):
            break
        if end < 0:
            return None
        pos = end + 1
    else:
        return None
    start = end + 1
    if end < 0 or _NON_SPACE.search(data, start) is None or b'"' in data or data.find(b"#", start) >= 0 or \
            "#" in line:
        return None
    plain = plain_header(line)
    if plain is None:
        return None
    delimiter, header = plain
    keys = [column_key(h) for h in header]
    selected = _select_columns(header, keys, columns, path)
    width = len(header)
    d, db = delimiter, delimiter.encode("ascii")
    only_delims = db * (width - 1)
    if data.startswith(only_delims + b"\n", start) or data.find(b"\n" + only_delims + b"\n", start) >= 0 or \
            data.endswith(b"\n" + only_delims) or data.endswith(b"\n" + only_delims + b"\n") or \
            (len(data) - start == len(only_delims) and data.endswith(only_delims)):
        return None  # a row of empty cells (dropped by the careful parser)
    need: list[int] = []
    for idx in selected.values():
        need += list(idx or [])
    for names in (_TIME, _HEADING):
        found = next((n for n in names if n in keys), None)
        if found is not None:
            need.append(keys.index(found))
    need = list(range(width)) if every_column else sorted(set(need))

    def _arrow(data: bytes, offset: int, cols: list[int]) -> np.ndarray | None:
        """Columns ``cols`` by pyarrow's reader (0.2 s of CPU where np.loadtxt takes 0.8 on a 50 MB flight log,
        issue 23); None without pyarrow or for a ragged row, an empty or non-number cell: np.loadtxt decides."""
        try:
            import pyarrow as pa
            import pyarrow.csv as pacsv
            from .arrow_input import arrow_owned   # pyarrow's memory: no GIL needed to free it (its docstring)
        except ImportError:
            return None
        names = [f"c{i}" for i in range(width)]
        read = pacsv.ReadOptions(use_threads=True, column_names=names)
        parse = pacsv.ParseOptions(delimiter=d, quote_char=False, ignore_empty_lines=True)
        convert = pacsv.ConvertOptions(include_columns=[names[c] for c in cols], null_values=[],  # "" is an error
                                       column_types={names[c]: pa.float64() for c in cols})
        try:
            table = pacsv.read_csv(arrow_owned(memoryview(data)[offset:]), read_options=read,
                                   parse_options=parse, convert_options=convert)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            return None
        if not table.num_rows:
            return None
        out = np.empty((len(cols), table.num_rows))   # column by column: contiguous writes, returned as (n, k)
        for j in range(len(cols)):
            out[j] = np.concatenate([np.frombuffer(chunk.buffers()[1], np.float64, len(chunk), 8 * chunk.offset)
                                     for chunk in table.column(j).chunks])
        return out.T

    def load(buf: bytes, offset: int):
        """Every row has exactly `width` cells: each has at least `width` (the last column is read) and the
        delimiters add up to (width - 1) per row; when the last column is not numeric, count them line by line."""
        def source():
            raw = io.BytesIO(buf)
            raw.seek(offset)
            return io.TextIOWrapper(raw, encoding="ascii")

        cols = sorted(set(need) | {width - 1})
        values = _arrow(buf, offset, cols)
        if values is not None:
            return values, cols, False
        try:
            values = np.loadtxt(source(), delimiter=d, usecols=cols, ndmin=2, comments=None, dtype=np.float64)
            # the delimiters counted here, where np.loadtxt read the rows (pyarrow refuses a ragged row itself)
            return values, cols, data.count(db, start) != values.shape[0] * (width - 1)
        except ValueError:
            if width - 1 in need:
                raise
        values = np.loadtxt(source(), delimiter=d, usecols=need, ndmin=2, comments=None, dtype=np.float64)
        arr = np.frombuffer(buf, dtype=np.uint8)[offset:]
        ends = np.flatnonzero(arr == 10)
        ends = np.append(ends, arr.size) if arr.size and arr[-1] != 10 else ends
        starts = np.concatenate([[0], ends[:-1] + 1])
        nonempty = ends > starts
        per_line = np.diff(np.concatenate([[0], np.searchsorted(np.flatnonzero(arr == ord(d)), ends)]))
        ragged = bool(np.any(per_line[nonempty] != width - 1)) or int(nonempty.sum()) != values.shape[0]
        return values, need, ragged

    try:
        values, cols, ragged = load(data, start)
    except ValueError:
        if not (data.find(db + db, start) >= 0 or data.find(b"\n" + db, start) >= 0 or
                data.find(db + b"\n", start) >= 0 or data.startswith(db, start) or data.endswith(db)):
            return None  # a cell that is not a number: the careful parser reports it
        # empty cells -> "nan" (two passes cover runs of empty cells); blank-only cells go the careful way
        body = data[start:].replace(db + db, db + b"nan" + db).replace(db + db, db + b"nan" + db)
        body = body.replace(b"\n" + db, b"\nnan" + db).replace(db + b"\n", db + b"nan\n")
        if body.startswith(db):
            body = b"nan" + body
        if body.endswith(db):
            body = body + b"nan"
        values, cols, ragged = load(body, 0)
    if ragged:
        return None  # the careful parser reports the row
    where = {col: j for j, col in enumerate(cols)}

    def column_block(idx: list[int]) -> np.ndarray:
        return np.ascontiguousarray(values[:, [where[c] for c in idx]])

    return header, selected, keys, column_block


#: a character other than white space (as ``str.isspace`` sees ASCII: \x1c-\x1f are white space to it)
_NON_SPACE = re.compile(rb"[^ \t\n\r\x0b\x0c\x1c-\x1f]")


def plain_header(line: str) -> tuple[str, list[str]] | None:
    """(delimiter, cells) of a header line the fast readers can take, or None: a delimiter other than ``,``
    ``;`` or tab, or cells that are all numbers (the careful parser says what is wrong)."""
    try:
        delimiter = csv.Sniffer().sniff(line, delimiters=",;\t ").delimiter
    except csv.Error:
        delimiter = ","
    if delimiter not in ",;\t":
        return None
    header = [h.strip() for h in next(csv.reader([line], delimiter=delimiter, skipinitialspace=True))]
    if all(_is_number(h) for h in header if h):
        return None
    return delimiter, header


def _parse_careful(text: str, path, columns: str | None):
    """Cell-by-cell parse (any dialect, quotes, comments between rows); every error message comes from here."""
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(f"{path}: no header row found")
    try:
        dialect = csv.Sniffer().sniff(lines[0], delimiters=",;\t ")
        delimiter = dialect.delimiter
    except csv.Error:
        delimiter = ","
    reader = csv.reader(io.StringIO("\n".join(lines)), delimiter=delimiter, skipinitialspace=True)
    try:
        rows = list(reader)
    except csv.Error:  # a cell over csv.field_size_limit() (131,072 characters): no recording has one
        raise InputError(f"{path}: line {reader.line_num}: a cell longer than a CSV field may be "
                         f"({csv.field_size_limit():,} characters; an unclosed quote makes one): not a CSV "
                         "recording, check the file") from None
    header = [h.strip() for h in rows[0]]
    keys = [column_key(h) for h in header]
    if all(_is_number(h) for h in header if h):
        raise InputError(f"{path}: the first row holds numbers, not column names; add a header like 't,mx,my,mz'")
    body = rows[1:]
    if not body:
        raise InputError(f"{path}: the file has a header but no data rows")

    selected = _select_columns(header, keys, columns, path)
    width = len(header)
    body = [r for r in body if any(c.strip() for c in r)]   # a row of empty cells is dropped, never refused
    short = next((i for i, r in enumerate(body) if len(r) != width), None)
    if short is not None:   # rows named by the file's line, comment and blank lines counted (csv_lines)
        raise InputError(f"{path}: row {data_row_line(path, short)} has a different number of cells than the "
                         f"header ({width})")

    def column_block(idx: list[int]) -> np.ndarray:
        out = np.empty((len(body), len(idx)))
        for j, col in enumerate(idx):
            try:
                out[:, j] = [float(r[col]) if r[col].strip() else np.nan for r in body]
            except ValueError:
                bad = next(i for i, r in enumerate(body) if r[col].strip() and not _is_number(r[col]))
                raise InputError(f"{path}: row {data_row_line(path, bad)}, column {header[col]!r}: "
                                 f"{body[bad][col]!r} is not a number{not_a_number_hint(body[bad], body[bad][col])}"
                                 ) from None
        return out

    return header, selected, keys, column_block


def _assemble(path, header, selected, keys, column_block, units, accel_units, gyro_units,
              evidence: TimeEvidence | None = None) -> Recording:
    mag = column_block(selected["mag"])
    accel = column_block(selected["accel"]) if selected.get("accel") else None
    gyro = column_block(selected["gyro"]) if selected.get("gyro") else None
    # all empty? a finite value among the first rows answers at once (a full pass over 1e6 rows otherwise)
    if accel is not None and np.isnan(accel[:100]).all() and np.isnan(accel).all():
        accel = None
    if gyro is not None and np.isnan(gyro[:100]).all() and np.isnan(gyro).all():
        gyro = None
    if accel is not None:
        scale = accel_scale(accel, accel_units, path)
        accel = accel if scale == 1.0 else accel * scale   # every column_block is a fresh array: no copy needed
    if gyro is not None:
        if gyro_units not in GYRO_UNITS:
            raise InputError(f"unknown gyro unit {gyro_units!r}; use rad/s or deg/s")
        if gyro_units == "deg/s":
            gyro = np.radians(gyro)
    elif gyro_units != "rad/s":   # the default; another unit was asked for a gyro that is not there
        warnings.warn(f"{Path(path).name}: --gyro-units {gyro_units} given, but the recording has no gyro readings "
                      "(no gx, gy, gz values): the option changes nothing; drop it, or name the gyro columns with "
                      "--columns", stacklevel=3)
    t, counted = None, {}
    col = time_column(keys)
    if col is not None:
        values = column_block([col])[:, 0]
        t = _time_seconds(values, header[col], path, evidence)
        if t is not None and is_sample_index(values, header[col], evidence or time_evidence(values)):
            counted = {TIME_UNIT: TIME_IS_SAMPLE_INDEX}
    heading = None
    for name in _HEADING:
        if name in keys:
            heading = column_block([keys.index(name)])[:, 0]
            break
    if units:
        unit, unit_source = normalise_unit(units), "option"
    else:
        found = unit_from_header(header[selected["mag"][0]])
        unit_source = "default" if found is None else "header"
        unit = found or "counts"
    return Recording(mag=mag, units=unit, t_s=t, accel_mps2=accel, gyro_rad_s=gyro,
                     reference_heading_deg=heading, source=str(path), metadata={"units_source": unit_source, **counted})


#: median |accel| a recording can have in g and in m/s^2 (gravity, give or take a vehicle's accelerations): what
#: --accel-units auto tells the units by, and what a stated unit must agree with
ACCEL_NORM_G = (0.5, 2.0)
ACCEL_NORM_MPS2 = (5.0, 20.0)


def _fitting_unit(norm: float) -> str | None:
    """The accelerometer unit in which a median magnitude ``norm`` is gravity's, None when neither is."""
    if ACCEL_NORM_G[0] < norm < ACCEL_NORM_G[1]:
        return "g"
    if ACCEL_NORM_MPS2[0] < norm < ACCEL_NORM_MPS2[1]:
        return "mps2"
    return None


def accel_scale(accel: np.ndarray | None, accel_units: str, path, option: str = "--accel-units {}") -> float:
    """m/s^2 per unit of the accelerometer columns ``accel``: from ``accel_units`` (g, mps2) or, with "auto", from
    their median magnitude. A stated unit is checked against that magnitude when ``accel`` is given: one in which
    gravity is not ~9.8 m/s^2 (m/s^2 data read as g, or the reverse) is refused, naming the unit that fits -- the
    fit itself uses the directions only, but the written tables (apply, extract) would carry a wrong number.
    ``option``: how the refusals spell the option with a unit in ``{}`` (the CLI's flag; the Python API's keyword,
    ``'accel_units="{}"'``)."""
    either = f"{option.format('g')} or {option.format('mps2')}"
    if accel_units not in ACCEL_UNITS:
        raise InputError(f"unknown accelerometer unit {accel_units!r}; use g, mps2 or auto")
    scale = {"g": STANDARD_GRAVITY_MPS2, "mps2": 1.0}.get(accel_units)
    if accel is None:
        if scale is None:
            raise InputError(f"{option.format('auto')} needs the accelerometer's samples to tell the unit")
        return scale
    with np.errstate(invalid="ignore"):
        norms = np.linalg.norm(accel, axis=1)
    norms = norms[np.isfinite(norms)]
    if norms.size == 0:
        if scale is None:
            raise InputError(f"{path}: no row has all three accelerometer values, so their unit cannot be told; "
                             f"pass {either}")
        return scale
    norm = float(np.median(norms))
    fits = _fitting_unit(norm)
    if scale is None:
        if fits is None:
            raise InputError(f"{path}: accelerometer magnitude {norm:.3g} is neither ~1 g nor ~9.8 m/s^2; "
                             f"pass {either}")
        return STANDARD_GRAVITY_MPS2 if fits == "g" else 1.0
    if fits == accel_units:
        return scale
    shown = "1 g" if accel_units == "g" else "9.8 m/s^2"
    fix = (f"its readings are in {'g' if fits == 'g' else 'm/s^2'}: pass {option.format(fits)} (or auto)"
           if fits else "neither g nor m/s^2 fits (milli-g or raw counts?): convert it to g or m/s^2")
    raise InputError(f"{path}: {option.format(accel_units)}, but the accelerometer's median magnitude is {norm:.3g} "
                     f"(gravity at rest is {shown}); {fix}")
