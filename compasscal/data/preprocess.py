"""Cleaning before a fit: drop unusable samples (and count them), pick the quasi-static ones for gravity. The check
for samples recorded twice is ``duplicates``'. Thresholds are named so users and tests can see them, as in ArduPilot's CompassCalibrator."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..core.arrays import every_column, median, row_norms
from ..core.errors import FitRefused
from ..core.units import STANDARD_GRAVITY_MPS2
# the duplicate check; its names are importable from here too, as before it had its own module
from .duplicates import DUPLICATE_BLOCK, _coarse, _duplicates, _row_digest, first_occurrence  # noqa: F401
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
