"""Cleaning before a fit: drop unusable samples (and count them), pick the quasi-static ones for gravity.
Thresholds are named so users and tests can see them, as in ArduPilot's CompassCalibrator."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..core.arrays import every_column, median, row_norms
from ..core.errors import FitRefused
from ..core.units import STANDARD_GRAVITY_MPS2
from .provenance import EXTRACTED_LOG
from .recording import Recording
from .shots import shot_mask

#: a value at an axis' extreme that repeats in at least this share of samples is a clipped (saturated) reading
SATURATION_PLATEAU_SHARE = 0.01
#: ... and in at least this many samples
SATURATION_PLATEAU_MIN = 3
#: ... and this many times as many samples as each of the nearest values inside the range
SATURATION_PILEUP = 5.0
SATURATION_NEIGHBOURS = 5
#: integer full-scale codes of 16-bit sensors (raw counts), saturated whatever the data look like
INT16_LIMITS = (-32768.0, 32767.0)
#: this many identical consecutive readings means the sensor stopped updating
STUCK_RUN = 10
#: no magnetometer reading in any unit reaches this (Earth's field is 5e4 nT; 32-bit counts stop at 2e9): a
#: corrupted cell, dropped before anything is computed from it
MAX_READING = 1e12
#: an isolated outlier lies this many typical sizes from the recording's robust centre (the median reading), the
#: typical size being the larger of the median distance from that centre and the median |reading|: a recording
#: that mostly rests in one pose has a tiny median distance, but its real readings all lie within twice the field
#: (plus hard iron, which |reading| includes) of each other
OUTLIER_RADII = 10.0
#: ... and only a minority can be outliers: more than this share far out is another population (a disturbance),
#: which is left for the fit's own checks
OUTLIER_MAX_SHARE = 0.05
#: without time stamps, this many consecutive rows that all repeat earlier rows at one lag are a repeated block
DUPLICATE_BLOCK = 20
#: Recording.metadata key a reader sets when each row is a distinct sensor sample by the sensor's time stamps
DISTINCT_IN_TIME = "samples_distinct_in_time"
#: Recording.metadata "format" of logs whose time stamp is the logging loop's, not the sensor's (ArduPilot writes MAG
#: at its loop rate with the latest reading): there an unchanged reading at a new time may be a stale one
LOGGER_TIMED_FORMATS = ("dataflash",)
#: Recording.metadata key a thinning reader sets: the longest run of readings equal to the one before, among all
#: rows read (the rows kept may not show it)
LONGEST_REPEAT = "longest_repeat_run"
#: rows with a non-finite time stamp are dropped (counted, said) only where they are at most this share of the rows:
#: a stray bad stamp in a timed recording; more is a recording that is not (wholly) timed, whose every row is kept
#: and which is calibrated untimed, as one without a t column
NO_TIME_DROP_SHARE = 0.01
#: quasi-static: |accel| within this share of the recording's median |accel| ...
STATIC_ACCEL_TOLERANCE = 0.02
#: ... and body rate below this (rad/s), where a gyro is present: a hand-held calibration turns at 0.5-2 rad/s;
#: faster turning adds centripetal and tangential acceleration that the magnitude test does not always see
STATIC_GYRO_RAD_S = 2.0
#: without a gyro, samples within this share of standard gravity tell the recording's own g (accelerometer scale
#: errors stay below it; a vehicle's centripetal accelerations may not)
ACCEL_SCALE_TOLERANCE = 0.03
#: body rate (rad/s) below which a sample is taken as still when measuring the recording's own g
STILL_GYRO_RAD_S = 0.1


@dataclass(frozen=True)
class Cleaned:
    recording: Recording
    #: counts of dropped samples by reason
    dropped: dict[str, int]
    #: human-readable notes about what was found
    notes: tuple[str, ...]


def clean(rec: Recording) -> Cleaned:
    """Drop rows with NaN/inf or impossible magnetometer readings, isolated outliers, duplicated samples (a
    repeated block, or a time stamp and reading seen before), saturated readings and repeated (stuck) readings."""
    rec = _inf_as_nan(rec)
    notes: list[str] = []
    rec = _untimed_if_mostly_unstamped(rec, notes)
    mag = rec.mag
    n = len(rec)
    with np.errstate(invalid="ignore"):
        usable = every_column(np.abs(mag) < MAX_READING)   # NaN and inf compare false: one test for both reasons
    untimed = _untimed(rec) & usable
    every = bool(usable.all()) and not untimed.any()   # the usual case: the readings as they are, no zeroed copy
    if every:
        bad_value = implausible = np.zeros(n, dtype=bool)
    else:
        bad_value = ~every_column(np.isfinite(mag))
        implausible = ~usable & ~bad_value
        usable &= ~untimed
    # the magnetometer's columns, each contiguous, read once by the saturation and outlier checks (issue 23)
    columns = [np.ascontiguousarray(mag[:, j] if every else np.where(usable, mag[:, j], 0.0)) for j in range(3)]
    # clipping first: a plateau far out is a saturated sensor (with its own advice), not a scatter of glitches
    # mag as it is: with ``columns`` given only the int16 test reads it, and ``& usable`` drops what unusable rows flag
    saturated = _saturated(mag, rec.units == "counts", columns) & usable
    usable &= ~saturated
    outlier = _outliers(mag, usable, columns if every else None)
    # a sample identical to the previous one carries no new information (logs often sample faster than the
    # sensor updates) -- unless the reader has already told samples apart by the sensor's own time stamps, when an
    # unchanged reading is a real one; long runs of identical readings mean a stuck sensor either way
    same_as_previous = np.zeros(n, dtype=bool)
    same_as_previous[1:] = every_column(mag[1:] == mag[:-1])
    duplicate = _duplicates(rec, usable & ~outlier, notes,
                            readings_repeat=bool(same_as_previous.any()) or _coarse(columns[0]))
    keep = usable & ~(outlier | duplicate)
    # a new time stamp is a new sample even when the reading did not change (a quantised sensor at rest); an exact
    # repeat of (time, reading) is a duplicate, found above
    new_time = np.zeros(n, dtype=bool)
    if rec.t_s is not None and not _time_is_the_loggers(rec):
        with np.errstate(invalid="ignore"):
            new_time[1:] = np.isfinite(rec.t_s[1:]) & np.isfinite(rec.t_s[:-1]) & (rec.t_s[1:] != rec.t_s[:-1])
    repeated = same_as_previous & keep & ~new_time & (not rec.metadata.get(DISTINCT_IN_TIME, False))
    # a thinned recording keeps or drops a run of identical readings whole: the reader measured the longest run
    longest = max(_longest_run(same_as_previous), int(rec.metadata.get(LONGEST_REPEAT, 0)))
    if longest + 1 >= STUCK_RUN:
        notes.append(f"magnetometer repeated the same reading {longest + 1} times in a row (stuck or not updating)")
    keep &= ~repeated
    dropped = {"nan_or_inf": int(bad_value.sum()), "no_time": int(untimed.sum()), "implausible": int(implausible.sum()),
               "outlier": int(outlier.sum()), "duplicate": int(duplicate.sum()), "saturated": int(saturated.sum()),
               "repeated": int(repeated.sum())}
    dropped = {k: v for k, v in dropped.items() if v}
    notes += [_DROP_NOTES[reason].format(n=count) for reason, count in dropped.items() if reason in _DROP_NOTES]
    # every row kept (the usual case): the arrays as they are, not a copy of each (0.05 s at 1e6 rows, issue 23)
    out = (rec if keep.all() else rec.select(keep)).with_dropped(**dropped)
    if out.accel_mps2 is not None:
        accel_ok = every_column(np.isfinite(out.accel_mps2))
        if not accel_ok.all():
            notes.append(f"{int((~accel_ok).sum())} samples without a valid accelerometer reading")
    return Cleaned(recording=out, dropped=dropped, notes=tuple(notes))


_DROP_NOTES = {
    "no_time": "{n} samples without a finite time stamp (NaN or inf in the time column) dropped: the lag and the "
               "gyro's criteria pair samples by their time",
    "implausible": f"{{n}} samples with a magnetometer value of {MAX_READING:g} or more dropped (no sensor reads that: "
                   "corrupted cells)",
    "outlier": f"{{n}} isolated outlier samples dropped (over {OUTLIER_RADII:g} times the typical field away from the "
               "median reading: glitches or corrupted cells)",
    "duplicate": "{n} duplicated samples dropped (repeated blocks of the recording carry no new information)",
    "saturated": "{n} saturated samples dropped (the field exceeded the sensor's range: reduce the hard iron near the "
                 "sensor or use a larger range)",
}


def _untimed(rec: Recording) -> np.ndarray:
    """Rows of a timed recording whose time stamp is NaN or inf: dropped as a NaN reading is (one such stamp
    stopped the lag's measurement and changed the model: broad_01 accepted at 2.6 deg, refused at 5.51 without
    it). A recording without one finite stamp, or with more unstamped rows than NO_TIME_DROP_SHARE, is untimed as it
    stands (``_untimed_if_mostly_unstamped``; no row dropped for it)."""
    if rec.t_s is None:
        return np.zeros(len(rec), dtype=bool)
    finite = np.isfinite(rec.t_s)
    return ~finite if finite.any() else np.zeros(len(rec), dtype=bool)


def _untimed_if_mostly_unstamped(rec: Recording, notes: list[str]) -> Recording:
    """The recording without its time column (t_s None) where more than NO_TIME_DROP_SHARE of its rows lack a finite
    stamp (10 stamps of 14231 rows: all others dropped, refused; untimed, full at 0.83 deg); said in ``notes``. Only
    rows with a finite reading count (wholly NaN rows, 3 %, made a timed recording untimed: final read)."""
    if rec.t_s is None:
        return rec
    readable = every_column(np.isfinite(rec.mag))
    missing, n = int(np.count_nonzero(~np.isfinite(rec.t_s) & readable)), int(readable.sum())
    if missing <= NO_TIME_DROP_SHARE * n or missing == n:   # (no stamp at all: untimed as it stands)
        return rec
    notes.append(f"{missing} of {n} readable samples have no finite time stamp (over {NO_TIME_DROP_SHARE:.0%}: "
                 "not a stray bad stamp): every sample is kept and the recording calibrated untimed, so the "
                 "magnetometer's lag behind the gyro is not measured")
    return replace(rec, t_s=None)


def _inf_as_nan(rec: Recording) -> Recording:
    """The recording with an inf accelerometer or gyro cell made NaN: no sensor read it, as none read a NaN, and every
    later step then treats the two alike (an inf gyro cell stopped the lag's measurement, an inf accelerometer cell
    the gravity it averages, where a NaN cell costs only its row; two rows alike with an inf were duplicates where two
    with a NaN are not). The magnetometer's inf and NaN are dropped alike, as nan_or_inf."""
    def finite_or_nan(values: np.ndarray | None) -> np.ndarray | None:
        return values if values is None or not np.isinf(values).any() else np.where(np.isinf(values), np.nan, values)

    accel, gyro = finite_or_nan(rec.accel_mps2), finite_or_nan(rec.gyro_rad_s)
    if accel is rec.accel_mps2 and gyro is rec.gyro_rad_s:
        return rec
    return replace(rec, accel_mps2=accel, gyro_rad_s=gyro)


def _time_is_the_loggers(rec: Recording) -> bool:
    """True when the time stamps say when a log wrote the reading, not when the sensor took it (DataFlash, MAVLink
    messages; or a table extract wrote from such a log, by its sidecar): a new time stamp is then no new sample."""
    log = rec.metadata.get(EXTRACTED_LOG)
    meta = log["metadata"] if isinstance(log, dict) and isinstance(log.get("metadata"), dict) else rec.metadata
    return meta.get("format") in LOGGER_TIMED_FORMATS or "mavlink_message" in meta


def _outliers(mag: np.ndarray, usable: np.ndarray, columns: list[np.ndarray] | None = None) -> np.ndarray:
    """Isolated gross outliers: far from the median reading in units of the median distance from it (both robust
    to the outliers themselves), and few (see OUTLIER_MAX_SHARE). ``columns``: mag's columns, contiguous, where
    every row is usable."""
    flags = np.zeros(mag.shape[0], dtype=bool)
    if usable.sum() < 10:
        return flags
    every = bool(usable.all())
    if every and columns is not None and _none_far(columns):
        return flags   # what the medians below would find: no reading far out (proved without them)
    good = mag if every else mag[usable]
    cols = columns if every and columns is not None else [np.ascontiguousarray(good[:, j]) for j in range(3)]
    centre = [median(c) for c in cols]   # the column medians, without an (N, 3) copy
    with np.errstate(over="ignore", invalid="ignore"):
        radius = row_norms([c - m for c, m in zip(cols, centre)])
        size = row_norms(cols)
    typical = max(median(radius), median(size))
    if not typical > 0:
        return flags
    far = ~(radius <= OUTLIER_RADII * typical)
    if far.sum() > OUTLIER_MAX_SHARE * good.shape[0]:
        return flags
    flags[far if every else np.flatnonzero(usable)[far]] = True
    return flags


#: rows of the evenly spaced sample whose low quantile bounds the median |reading| from below (``_none_far``)
_BOUND_SAMPLE = 4096
#: ... that quantile (well below the median: a miss only costs the medians' time)
_BOUND_QUANTILE = 0.25
#: relative margin for rounding in the bound's comparison (the arithmetic's own errors are ~1e-15)
_BOUND_MARGIN = 1e-9


def _none_far(cols: list[np.ndarray]) -> bool:
    """True only when ``_outliers`` would flag no reading of the finite columns ``cols`` (every row usable), proved
    without its five medians (0.05 s per 1e6 rows, issue 23): each column's median lies within the column's range,
    so no reading is farther from the median reading than the diagonal of the readings' bounding box; the typical
    size is at least median |reading|, which is at least sqrt(t) when at most half the readings have |m|^2 < t (t: a
    low quantile of an evenly spaced sample, checked by counting every row). Where the diagonal stays under
    OUTLIER_RADII such lower bounds, nothing is far; else (or if the count fails) the medians decide."""
    n = cols[0].size
    diagonal2 = 0.0
    for c in cols:
        extent = float(c.max()) - float(c.min())
        diagonal2 += extent * extent
    size2 = cols[0] * cols[0]   # |m|^2 as row_norms sums it, without the square root
    for c in cols[1:]:
        size2 += c * c
    sample = np.sort(size2[::max(1, n // _BOUND_SAMPLE)])
    t = float(sample[int(_BOUND_QUANTILE * (sample.size - 1))])
    if not (t > 0 and np.count_nonzero(size2 < t) <= (n - 1) // 2):   # then both middle |m| >= sqrt(t)
        return False
    low = OUTLIER_RADII * np.sqrt(t)
    return math.sqrt(diagonal2) * (1 + _BOUND_MARGIN) <= low * (1 - _BOUND_MARGIN)


#: values of the evenly spaced sample ``_coarse`` looks at, and the share of them that must differ for a fine resolution
_COARSE_SAMPLE, _COARSE_DISTINCT = 4096, 0.9


def _coarse(column: np.ndarray) -> bool:
    """Whether the readings are so coarsely resolved that some likely repeat (equal values in an evenly spaced sample of
    a column): then the duplicate check hashes every column at once. Only the way the check runs, never its answer."""
    sample = column[::max(1, column.size // _COARSE_SAMPLE)]
    return bool(np.unique(sample).size < _COARSE_DISTINCT * sample.size)


def _duplicates(rec: Recording, usable: np.ndarray, notes: list[str], readings_repeat: bool = True) -> np.ndarray:
    """Samples recorded twice: a block of at least DUPLICATE_BLOCK rows whose readings repeat earlier rows at one
    lag (a recording pasted in again, with or without new time stamps; single repeated readings happen in quantised
    data and are not flagged here), and with time stamps also any (time, reading) pair seen before.
    ``readings_repeat``: some magnetometer reading is known to repeat (then all columns are hashed at once)."""
    n = len(rec)
    flags = np.zeros(n, dtype=bool)
    index = np.flatnonzero(usable)
    if index.size < 2:
        return flags
    every = index.size == n   # every row usable (the usual case): no copy of the rows by index
    parts = [rec.mag] + [a for a in (rec.accel_mps2, rec.gyro_rad_s) if a is not None]
    digest, unique = None, False
    if every and not any(np.isnan(a).any() for a in parts[1:]):   # (the usable readings are finite)
        # the row hash first_occurrence makes, from the readings where they lie: where no hash repeats (the usual
        # case) no row repeats, and the table of all readings is never made (0.02 s per 1e6 rows, issue 23)
        columns = [a[:, j] for a in parts for j in range(a.shape[1])]
        if len(parts) > 1 and not readings_repeat:
            # the magnetometer's columns first: a row repeats only where its reading does, and where no reading
            # repeats (the usual case of a float recording) the other columns are never hashed (0.02 s per 1e6
            # rows, issue 23); else the hash goes on from there, to the same digest as all columns at once
            digest = _row_digest(columns[:3], n)
            unique = not _repeats(digest).size
            if not unique:
                digest = _row_digest(columns[3:], n, digest)
        else:
            digest = _row_digest(columns, n)
    repeated = None if digest is None else (np.empty(0, dtype=np.uint64) if unique else _repeats(digest))
    if repeated is not None and not repeated.size:
        first = np.arange(n)
        repeat = np.zeros(n, dtype=bool)
        readings = None
    else:
        readings = np.empty((n, 3 * len(parts)), order="F")   # column-major: the row hash reads whole columns
        for k, part in enumerate(parts):
            readings[:, 3 * k:3 * k + 3] = part
        readings = readings if every else readings[index]
        first = first_occurrence(readings, digest, repeated)
        repeat = _repeated_blocks(readings, first)
    t = rec.t_s if rec.t_s is None or every else rec.t_s[index]
    if t is not None and np.isfinite(t).all():
        backwards = int(np.sum(np.diff(t) < 0))
        # a (time, reading) pair can repeat only among rows whose reading repeats: only those are compared
        again = np.flatnonzero(first != np.arange(index.size))
        members = np.union1d(again, first[again])
        if members.size and readings is not None:
            pair_first = first_occurrence(np.column_stack([t[members], readings[members]]))
            repeat[members] |= np.arange(members.size) > pair_first
        if backwards and not repeat.any():
            notes.append(f"time goes backwards {backwards} time(s) (recordings joined or re-ordered?); samples "
                         "kept in file order")
    flags[repeat if every else index[repeat]] = True
    return flags


#: odd 64-bit multiplier of the row hash (2^64 / golden ratio)
_HASH_MULTIPLIER = np.uint64(0x9E3779B97F4A7C15)


def _row_digest(columns: list[np.ndarray], n: int, digest: np.ndarray | None = None) -> np.ndarray:
    """first_occurrence's 64-bit hash of the rows whose columns (each n finite values) are ``columns``; ``digest``:
    the hash of the columns before these, which is carried on (in place) to that of all of them."""
    digest = np.zeros(n, dtype=np.uint64) if digest is None else digest
    column = np.empty(n)
    shifted = np.empty(n, dtype=np.uint64)
    for values in columns:   # column by column: no copy of the whole table (issue 23)
        np.add(values, 0.0, out=column)                           # -0.0 + 0.0 = 0.0: equal values, equal bits
        digest ^= column.view(np.uint64)
        digest *= _HASH_MULTIPLIER                                # wraps modulo 2^64, as meant
        np.right_shift(digest, np.uint64(29), out=shifted)
        digest ^= shifted
    return digest


def _repeats(digest: np.ndarray) -> np.ndarray:
    """The hashes seen more than once (a plain sort finds them, ~3x faster than the argsort)."""
    ordered = np.sort(digest)
    return ordered[1:][ordered[1:] == ordered[:-1]]


def first_occurrence(rows: np.ndarray, digest: np.ndarray | None = None,
                     repeated: np.ndarray | None = None) -> np.ndarray:
    """For each row (N, k) the index of the first row equal to it (a row with a NaN equals only itself): what
    ``np.unique(rows, axis=0, return_index=True, return_inverse=True)`` gives as ``first[inverse]``.

    One sort of a 64-bit hash of each row's bits (with -0.0 taken as 0.0) instead of the lexicographic sort of
    every column that np.unique does (2.3 s for 1e6 rows of 6 columns, 0.3 s this way). Equal rows have equal
    hashes and so sit together; only neighbours with equal hashes are compared, and a hash shared by unequal rows
    is answered by np.unique. ``digest``: the rows' ``_row_digest``, where known (used only where no row has a NaN),
    and ``repeated`` its ``_repeats``, where known (the digest is then not sorted again).
    """
    n = rows.shape[0]
    first = np.arange(n)
    rows = np.asarray(rows, dtype=np.float64)
    nan = ~every_column(~np.isnan(rows))
    has_nan = bool(nan.any())
    finite = np.flatnonzero(~nan) if has_nan else first
    if finite.size < 2:
        return first
    if digest is None or has_nan:
        digest = _row_digest([rows[finite, j] if has_nan else rows[:, j] for j in range(rows.shape[1])], finite.size)
        repeated = None
    repeated = _repeats(digest) if repeated is None else repeated   # only the rows of these go on
    if repeated.size == 0:
        return first
    members = np.flatnonzero(np.isin(digest, repeated))
    rows_of = finite[members]
    order = np.argsort(digest[members])                            # (not stable: the first is the group's minimum)
    sorted_digest = digest[members][order]
    same = sorted_digest[1:] == sorted_digest[:-1]                 # candidates: equal hashes
    pairs = np.flatnonzero(same)
    rows_at = rows_of[order]
    equal = np.all(rows[rows_at[pairs]] == rows[rows_at[pairs + 1]], axis=1)
    if not equal.all():                                            # two different rows, one hash: exact path
        _, index, inverse = np.unique(rows[finite] + 0.0, axis=0, return_index=True, return_inverse=True)
        first[finite] = finite[index[inverse.ravel()]]
        return first
    start = np.concatenate(([0], np.flatnonzero(~same) + 1))       # first sorted position of each group
    group = np.cumsum(np.concatenate(([True], ~same))) - 1
    first[rows_at] = np.minimum.reduceat(rows_at, start)[group]
    return first


def _repeated_blocks(rows: np.ndarray, first: np.ndarray | None = None) -> np.ndarray:
    """Rows in runs of at least DUPLICATE_BLOCK consecutive rows that each repeat an earlier row at the same lag
    (``first``: ``first_occurrence(rows)``, when known)."""
    lag = np.arange(rows.shape[0]) - (first_occurrence(rows) if first is None else first)
    same = np.concatenate(([False], (lag[1:] == lag[:-1]) & (lag[1:] > 0)))
    starts = same & ~np.concatenate(([False], same[:-1]))  # second row of each constant-lag run
    run_id = np.cumsum(starts) * same
    if not run_id.any():
        return np.zeros(rows.shape[0], dtype=bool)
    length = np.bincount(run_id)  # rows in each run after its first
    long_run = length[run_id] + 1 >= DUPLICATE_BLOCK
    return (same & long_run) | np.concatenate((long_run[1:] & same[1:] & starts[1:], [False]))


def _saturated(mag: np.ndarray, raw_counts: bool, columns: list[np.ndarray] | None = None) -> np.ndarray:
    """Readings at a clipping limit: 16-bit full-scale codes (raw counts only), or a plateau at an axis' extreme.

    Clipping piles samples up at the limit; a quantised static recording merely touches its extremes a few
    times, as often as the values next to them. A plateau therefore needs SATURATION_PLATEAU_SHARE of the samples
    and SATURATION_PILEUP times as many samples as the nearest values inside it. ``columns``: mag's columns
    (contiguous), if known, with unusable readings zeroed.
    """
    n = mag.shape[0]
    flags = np.zeros(n, dtype=bool)
    if n == 0:
        return flags
    if raw_counts:
        flags |= np.any((mag <= INT16_LIMITS[0]) | (mag >= INT16_LIMITS[1]), axis=1) & np.all(mag == np.round(mag), 1)
    need = max(SATURATION_PLATEAU_MIN, int(np.ceil(SATURATION_PLATEAU_SHARE * n)))
    for axis in range(3):  # three columns, not a per-sample loop
        column = mag[:, axis] if columns is None else columns[axis]
        if max(np.count_nonzero(column == column.max()), np.count_nonzero(column == column.min())) < need:
            continue   # neither extreme holds a plateau's share: no sort needed (the usual case, issue 23)
        values, counts = np.unique(column, return_counts=True)
        for end, inner in ((-1, slice(-1 - SATURATION_NEIGHBOURS, -1)), (0, slice(1, 1 + SATURATION_NEIGHBOURS))):
            neighbours = counts[inner]
            typical = neighbours.mean() if neighbours.size else 0.0
            if counts[end] >= need and counts[end] >= SATURATION_PILEUP * max(typical, 1.0):
                flags |= column == values[end]
    return flags


def longest_run(flags: np.ndarray) -> int:
    """The longest run of True in ``flags``."""
    return _longest_run(flags)


def _longest_run(flags: np.ndarray) -> int:
    if not flags.any():
        return 0
    padded = np.concatenate([[0], flags.astype(np.int8), [0]])
    edges = np.flatnonzero(np.diff(padded))
    return int(np.max(edges[1::2] - edges[0::2]))


def recording_gravity(rec: Recording, norm: np.ndarray | None = None) -> float:
    """The recording's own g in m/s^2 (accelerometer scale errors of a few % are common), NaN without one.

    From still samples when a gyro says which they are (on a vehicle most samples may carry centripetal
    acceleration), else from the samples near standard gravity, else the median magnitude.
    """
    if rec.accel_mps2 is None:
        return float("nan")
    norm = row_norms(rec.accel_mps2) if norm is None else norm   # (``norm``: those row norms, known)
    finite = np.isfinite(norm)
    if not finite.any():
        return float("nan")
    rate = row_norms(rec.gyro_rad_s) if rec.gyro_rad_s is not None else None
    with np.errstate(invalid="ignore"):
        still = finite & (rate < STILL_GYRO_RAD_S) if rate is not None else np.zeros_like(finite)
        near_standard = finite & (np.abs(norm / STANDARD_GRAVITY_MPS2 - 1.0) <= ACCEL_SCALE_TOLERANCE)
    if still.sum() >= 20:
        return median(norm[still])
    if near_standard.sum() >= 20:
        return median(norm[near_standard])
    return median(norm[finite])


def quasi_static_mask(rec: Recording) -> np.ndarray:
    """Samples where the accelerometer measures gravity only: |a| near g and low rotation rate; isolated shots
    without a gyro: |a| near the accelerometer's own sphere fitted to them (``shots.shot_mask``)."""
    if rec.accel_mps2 is None:
        return np.zeros(len(rec), dtype=bool)
    norm = row_norms(rec.accel_mps2)
    finite = np.isfinite(norm)
    if not finite.any():
        return finite
    shots = shot_mask(rec, finite, STATIC_ACCEL_TOLERANCE, ACCEL_SCALE_TOLERANCE)
    if shots is not None:
        return shots
    g = recording_gravity(rec, norm)
    rate = row_norms(rec.gyro_rad_s) if rec.gyro_rad_s is not None else None
    with np.errstate(invalid="ignore"):
        mask = finite & (np.abs(norm - g) <= STATIC_ACCEL_TOLERANCE * g)
        if rate is not None:
            mask &= ~(rate > STATIC_GYRO_RAD_S)
    return mask


def too_few_samples(n: int, minimum: int, what: str, fix: str, extra: str = "", why: str = "") -> FitRefused:
    """The one refusal (exit 3) for too few usable samples, in every command: the input is readable, the data just
    cannot support ``what`` -- a refusal, like poor coverage, not an input error. ``why``: what the minimum is made
    of, named in the line."""
    because = f" ({why})" if why else ""
    return FitRefused(f"only {n} usable samples{extra}; {what} needs at least {minimum}{because}: {fix}")


def require_samples(rec: Recording, minimum: int, model: str, why: str = "") -> None:
    """``too_few_samples`` when fewer than ``minimum`` usable samples are left for ``model``."""
    if len(rec) < minimum:
        dropped = ", ".join(f"{v} {k}" for k, v in rec.dropped.items())
        raise too_few_samples(len(rec), minimum, f"the {model} model",
                              "record longer while rotating the sensor through all orientations",
                              f" after dropping {dropped}" if dropped else "", why)
