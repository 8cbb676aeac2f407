"""The cleaning checks' shortcuts (outliers proved absent without medians, the magnetometer hashed first) answer as the
full checks do."""

import numpy as np
import pytest

from compasscal.data import preprocess
from compasscal.data.preprocess import OUTLIER_RADII, _none_far, _outliers


def _exact(mag: np.ndarray) -> np.ndarray:
    """``_outliers`` with the shortcut switched off (no ``columns``: the medians decide)."""
    return _outliers(mag, np.ones(mag.shape[0], dtype=bool))


def _columns(mag):
    return [np.ascontiguousarray(mag[:, j]) for j in range(3)]


def _sphere(rng, n, radius=48.0, offset=(12.0, -7.5, 21.0), noise=0.3):
    v = rng.normal(size=(n, 3))
    return radius * v / np.linalg.norm(v, axis=1, keepdims=True) + offset + rng.normal(0, noise, (n, 3))


@pytest.mark.parametrize("n", [30, 25_000, 300_000])
def test_a_calibration_recording_takes_the_shortcut_and_flags_nothing(n):
    mag = _sphere(np.random.default_rng(n), n)
    assert _none_far(_columns(mag))
    assert not _exact(mag).any()
    assert not _outliers(mag, np.ones(n, dtype=bool), _columns(mag)).any()


def test_the_shortcut_never_hides_an_outlier():
    # glitches from inside the cloud to far beyond OUTLIER_RADII typical sizes (log-uniform), hard iron from none to
    # several fields, none to a few % of the rows: where the shortcut says "none", the medians find none either
    taken = flagged = 0
    for seed in range(60):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(20, 20_000))
        mag = _sphere(rng, n, offset=rng.normal(0, 48.0 * rng.uniform(0, 4), 3))
        k = int(rng.integers(0, max(1, n // 20)))
        rows = rng.choice(n, size=k, replace=False)
        mag[rows] += rng.normal(size=(k, 3)) * 48.0 * np.exp(rng.uniform(np.log(0.1), np.log(4 * OUTLIER_RADII)))
        exact = _exact(mag)
        shortcut = _none_far(_columns(mag))
        if shortcut:
            assert not exact.any()
        assert np.array_equal(_outliers(mag, np.ones(n, dtype=bool), _columns(mag)), exact)
        taken += shortcut
        flagged += bool(exact.any())
    assert taken >= 10 and flagged >= 10   # both answers were exercised


def test_a_glitch_far_out_is_still_flagged():
    rng = np.random.default_rng(5)
    mag = _sphere(rng, 50_000)
    mag[1234] = (5e4, 0.0, 0.0)           # ~1000 fields away: a corrupted cell
    assert not _none_far(_columns(mag))
    flags = _outliers(mag, np.ones(len(mag), dtype=bool), _columns(mag))
    assert np.flatnonzero(flags).tolist() == [1234]


def test_a_failed_count_falls_back_to_the_medians(monkeypatch):
    # a sample quantile above the median (the sample unlike the whole) must not be taken as a bound
    monkeypatch.setattr(preprocess, "_BOUND_QUANTILE", 0.9)
    rng = np.random.default_rng(2)
    mag = _sphere(rng, 10_000)
    mag[:6000] *= 0.5                      # most readings small: the 90 % quantile of a sample is no lower bound
    assert not _none_far(_columns(mag))


def test_the_magnetometer_hash_carried_on_is_the_hash_of_all_columns():
    rng = np.random.default_rng(3)
    cols = [rng.normal(size=500) for _ in range(6)]
    start = preprocess._row_digest(cols[:3], 500)
    assert np.array_equal(preprocess._row_digest(cols[3:], 500, start), preprocess._row_digest(cols, 500))


@pytest.mark.parametrize("case", ["unique", "pasted block", "reading repeats, accel differs"])
def test_duplicates_found_alike_with_the_magnetometer_hashed_first(case):
    from compasscal.data.recording import Recording

    rng = np.random.default_rng(11)
    n = 3000
    mag, accel = _sphere(rng, n), rng.normal(0, 9.8, (n, 3))
    if case == "pasted block":
        mag[2000:2040], accel[2000:2040] = mag[500:540], accel[500:540]
    elif case == "reading repeats, accel differs":
        mag[2000:2040] = mag[500:540]
    rec = Recording(mag=mag, units="uT", accel_mps2=accel)
    usable = np.ones(n, dtype=bool)
    shortcut = preprocess._duplicates(rec, usable, [], readings_repeat=False)
    assert np.array_equal(shortcut, preprocess._duplicates(rec, usable, [], readings_repeat=True))
    assert shortcut.sum() == (40 if case == "pasted block" else 0)


def test_coarse_readings_are_hashed_at_once():
    # only the way the duplicate check runs: a resolution of 0.15 uT (or raw counts) repeats readings in a long
    # recording, and hashing the magnetometer first would then be a wasted pass; 1e-5 uT does not
    rng = np.random.default_rng(4)
    mag = _sphere(rng, 200_000)
    assert not preprocess._coarse(np.round(mag[:, 0], 5))
    assert preprocess._coarse(np.round(mag[:, 0] / 0.15) * 0.15)
    assert preprocess._coarse(np.round(mag[:, 0] * 10.0))
