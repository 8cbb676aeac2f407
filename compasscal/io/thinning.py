"""Which rows a thinned read keeps: a hash of each magnetometer reading, and levels that keep nested subsets.

Used by ``compasscal.io.csv_stream`` (``thin_recording``, the block-wise thinned read).
"""

from __future__ import annotations

import math

import numpy as np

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
