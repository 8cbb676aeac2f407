"""Samples recorded twice: blocks of rows repeated at one lag, and (time, reading) pairs seen before -- the
duplicate check of ``preprocess.clean``, and the row hash it finds equal rows by (``first_occurrence``)."""

from __future__ import annotations

import numpy as np

from ..core.arrays import every_column
from .recording import Recording

#: without time stamps, this many consecutive rows that all repeat earlier rows at one lag are a repeated block
DUPLICATE_BLOCK = 20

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
