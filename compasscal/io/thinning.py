"""Which rows a thinned read keeps: a hash of each magnetometer reading, and levels that keep nested subsets;
``thin_recording`` thins a recording read whole, ``compasscal.io.csv_stream.read_csv_streamed`` one read block by
block to the same rows.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..core.errors import InputError
from ..data.preprocess import LONGEST_REPEAT, longest_run
from ..data.recording import Recording

#: Recording.metadata key of a thinned read: {"rows": rows read, "kept": rows kept, "fraction": kept share}
THINNED = "thinned"
#: each thinning level keeps this share of the previous level's rows (2**-1/4: at least 84 % of the cap is used)
_LEVEL_FACTOR = 2.0 ** -0.25


def thinning_keys(mag: np.ndarray, first_row: int = 0) -> np.ndarray:
    """A pseudo-random uint64 per row, from the reading's bits: rows with the same magnetometer reading get the
    same key, so a thinned recording keeps repeats, duplicated blocks and stuck runs together (or drops them
    together) and ``compasscal.data.preprocess.clean`` still sees them. Rows without a finite reading are keyed by
    their row number, so that their share survives thinning too."""
    bits = np.ascontiguousarray(np.asarray(mag, dtype=np.float64) + 0.0).view(np.uint64).reshape(-1, 3)  # -0 -> 0
    key = _mix(bits[:, 0] ^ _mix(bits[:, 1] ^ _mix(bits[:, 2])))
    bad = ~np.all(np.isfinite(mag), axis=1)
    if bad.any():
        key[bad] = _mix(np.flatnonzero(bad).astype(np.uint64) + np.uint64(first_row))
    return key


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser (unsigned arithmetic wraps modulo 2**64 in numpy arrays, as intended here)."""
    x = np.asarray(x, dtype=np.uint64)
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def _keep(keys: np.ndarray, level: int) -> np.ndarray:
    """Rows a thinning ``level`` keeps: about _LEVEL_FACTOR**level of them; each level keeps a subset of the rows
    of the level below (so a block-wise reader may raise the level as it goes)."""
    if level == 0:
        return np.ones(keys.shape, dtype=bool)
    return (keys >> np.uint64(11)) < np.uint64(int(_LEVEL_FACTOR ** level * 2.0 ** 53))


def thinning_level(keys: np.ndarray, max_samples: int) -> int:
    """The lowest level that keeps at most ``max_samples`` of the rows with these keys."""
    level = 0
    while np.count_nonzero(_keep(keys, level)) > max_samples:
        level += max(1, int(math.log(max_samples / np.count_nonzero(_keep(keys, level))) / math.log(_LEVEL_FACTOR)))
    while level > 0 and np.count_nonzero(_keep(keys, level - 1)) <= max_samples:
        level -= 1
    return level


def thin_recording(rec: Recording, max_samples: int) -> Recording:
    """At most ``max_samples`` rows of ``rec``, chosen by a hash of the magnetometer reading (``thinning_keys``):
    a pseudo-random share of every part of the recording, attitude and time alike, the rows in file order. The
    fit on them is the fit of a recording that many times shorter; its predicted error is that of the samples
    kept (larger, never smaller, than the full recording's). ``metadata["thinned"]`` says how many were kept."""
    if max_samples < 1:
        raise InputError(f"max_samples must be at least 1, got {max_samples}")
    if len(rec) <= max_samples:
        return rec
    keys = thinning_keys(rec.mag)
    keep = _keep(keys, thinning_level(keys, max_samples))
    runs = _Repeats()
    runs.add(rec.mag)
    return _mark_thinned(rec.select(keep), len(rec), runs.longest)


def _mark_thinned(rec: Recording, rows: int, longest_repeat: int) -> Recording:
    if len(rec) == rows:
        return rec
    return replace(rec, metadata={**rec.metadata, LONGEST_REPEAT: longest_repeat,
                                  THINNED: {"rows": rows, "kept": len(rec), "fraction": len(rec) / rows}})


class _Repeats:
    """The longest run of magnetometer readings equal to the one before, over blocks (what clean() calls stuck)."""

    def __init__(self) -> None:
        self.longest, self._current = 0, 0
        self._last: np.ndarray | None = None

    def add(self, mag: np.ndarray) -> None:
        if not mag.shape[0]:
            return
        previous = mag[:1] if self._last is None else self._last
        same = np.all(mag == np.concatenate([previous, mag[:-1]]), axis=1)
        if self._last is None:
            same[0] = False
        breaks = np.flatnonzero(~same)
        if breaks.size == 0:  # the whole block continues the current run
            self._current += same.size
        else:
            self.longest = max(self.longest, self._current + int(breaks[0]), longest_run(same))
            self._current = same.size - 1 - int(breaks[-1])
        self.longest = max(self.longest, self._current)
        self._last = mag[-1:].copy()
