"""preprocess.first_occurrence: exactly what np.unique(axis=0) says, on rows with repeats, -0.0, NaN and a forced
hash collision."""

import numpy as np
import pytest

from compasscal.data import duplicates, preprocess
from compasscal.data.preprocess import first_occurrence


def reference(rows: np.ndarray) -> np.ndarray:
    _, first, inverse = np.unique(rows, axis=0, return_index=True, return_inverse=True)
    return first[inverse.ravel()]


@pytest.mark.parametrize("seed", range(5))
def test_matches_numpy_unique(seed):
    rng = np.random.default_rng(seed)
    base = rng.integers(-3, 4, size=(400, 4)).astype(float)      # few distinct values: many repeats
    rows = base[rng.integers(0, 400, 3000)]
    rows[rng.random(rows.shape) < 0.05] *= -1.0                   # -0.0 where a zero was flipped
    got = first_occurrence(rows)
    assert np.array_equal(got, reference(rows))
    assert np.all(got <= np.arange(len(rows)))


def test_nan_rows_equal_only_themselves():
    rows = np.array([[1.0, np.nan], [1.0, np.nan], [2.0, 3.0], [2.0, 3.0], [0.0, -0.0], [-0.0, 0.0]])
    assert first_occurrence(rows).tolist() == [0, 1, 2, 2, 4, 4]
    assert first_occurrence(rows).tolist() == reference(rows).tolist()


def test_hash_collision_takes_the_exact_path(monkeypatch):
    monkeypatch.setattr(duplicates, "_HASH_MULTIPLIER", np.uint64(0))   # every row hashes alike
    rows = np.array([[1.0, 2.0], [3.0, 4.0], [1.0, 2.0], [5.0, 6.0], [3.0, 4.0]])
    assert first_occurrence(rows).tolist() == [0, 1, 0, 3, 1]


def test_clean_hashes_the_readings_where_they_lie_and_finds_a_pasted_block():
    # clean() hashes the readings without making the table of them (issue 23); the digest it hands on is
    # first_occurrence's own, so a repeated block is still found, and a recording without repeats keeps every row
    from compasscal.data.recording import Recording

    rng = np.random.default_rng(7)
    n = 5000
    mag = rng.normal(size=(n, 3)) * 45.0
    accel = rng.normal(size=(n, 3))
    rows = np.column_stack([mag, accel])
    digest = preprocess._row_digest([rows[:, j] for j in range(6)], n)
    assert np.array_equal(digest, preprocess._row_digest([a[:, j] for a in (mag, accel) for j in range(3)], n))
    assert np.array_equal(first_occurrence(rows, digest), np.arange(n))
    assert preprocess.clean(Recording(mag=mag, accel_mps2=accel, units="uT")).dropped == {}
    mag[3000:3050], accel[3000:3050] = mag[100:150], accel[100:150]   # a block of 50 rows pasted in again
    rows = np.column_stack([mag, accel])
    digest = preprocess._row_digest([rows[:, j] for j in range(6)], n)
    assert np.array_equal(first_occurrence(rows, digest), reference(rows))
    assert preprocess.clean(Recording(mag=mag, accel_mps2=accel, units="uT")).dropped == {"duplicate": 50}
