"""Cleaning before a fit: drop unusable samples (and count them), pick the quasi-static ones for gravity.

Thresholds are named so users and tests can see them, as in ArduPilot's CompassCalibrator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import FitRefused
from .recording import Recording
from .units import STANDARD_GRAVITY_MPS2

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
    """Drop rows with NaN/inf magnetometer readings, saturated readings and repeated (stuck) readings."""
    mag = rec.mag
    n = len(rec)
    notes: list[str] = []
    bad_value = ~np.all(np.isfinite(mag), axis=1)
    saturated = _saturated(np.where(bad_value[:, None], 0.0, mag), rec.units == "counts") & ~bad_value
    keep = ~(bad_value | saturated)
    # a sample identical to the previous one carries no new information (logs often sample faster than the
    # sensor updates); long runs of identical readings mean a stuck sensor
    same_as_previous = np.zeros(n, dtype=bool)
    same_as_previous[1:] = np.all(mag[1:] == mag[:-1], axis=1)
    repeated = same_as_previous & keep
    longest = _longest_run(same_as_previous)
    if longest + 1 >= STUCK_RUN:
        notes.append(f"magnetometer repeated the same reading {longest + 1} times in a row (stuck or not updating)")
    keep &= ~repeated
    dropped = {"nan_or_inf": int(bad_value.sum()), "saturated": int(saturated.sum()), "repeated": int(repeated.sum())}
    dropped = {k: v for k, v in dropped.items() if v}
    if dropped.get("saturated"):
        notes.append(f"{dropped['saturated']} saturated samples dropped (the field exceeded the sensor's range: "
                     "reduce the hard iron near the sensor or use a larger range)")
    out = rec.select(keep).with_dropped(**dropped)
    if out.accel_mps2 is not None:
        accel_ok = np.all(np.isfinite(out.accel_mps2), axis=1)
        if not accel_ok.all():
            notes.append(f"{int((~accel_ok).sum())} samples without a valid accelerometer reading")
    return Cleaned(recording=out, dropped=dropped, notes=tuple(notes))


def _saturated(mag: np.ndarray, raw_counts: bool) -> np.ndarray:
    """Readings at a clipping limit: 16-bit full-scale codes (raw counts only), or a plateau at an axis' extreme.

    Clipping piles samples up at the limit; a quantised static recording merely touches its extremes a few
    times, as often as the values next to them. A plateau therefore needs SATURATION_PLATEAU_SHARE of the samples
    and SATURATION_PILEUP times as many samples as the nearest values inside it.
    """
    n = mag.shape[0]
    flags = np.zeros(n, dtype=bool)
    if n == 0:
        return flags
    if raw_counts:
        flags |= np.any((mag <= INT16_LIMITS[0]) | (mag >= INT16_LIMITS[1]), axis=1) & np.all(mag == np.round(mag), 1)
    need = max(SATURATION_PLATEAU_MIN, int(np.ceil(SATURATION_PLATEAU_SHARE * n)))
    for axis in range(3):  # three columns, not a per-sample loop
        values, counts = np.unique(mag[:, axis], return_counts=True)
        for end, inner in ((-1, slice(-1 - SATURATION_NEIGHBOURS, -1)), (0, slice(1, 1 + SATURATION_NEIGHBOURS))):
            neighbours = counts[inner]
            typical = neighbours.mean() if neighbours.size else 0.0
            if counts[end] >= need and counts[end] >= SATURATION_PILEUP * max(typical, 1.0):
                flags |= mag[:, axis] == values[end]
    return flags


def _longest_run(flags: np.ndarray) -> int:
    if not flags.any():
        return 0
    padded = np.concatenate([[0], flags.astype(np.int8), [0]])
    edges = np.flatnonzero(np.diff(padded))
    return int(np.max(edges[1::2] - edges[0::2]))


def recording_gravity(rec: Recording) -> float:
    """The recording's own g in m/s^2 (accelerometer scale errors of a few % are common), NaN without one.

    From still samples when a gyro says which they are (on a vehicle most samples may carry centripetal
    acceleration), else from the samples near standard gravity, else the median magnitude.
    """
    if rec.accel_mps2 is None:
        return float("nan")
    norm = np.linalg.norm(rec.accel_mps2, axis=1)
    finite = np.isfinite(norm)
    if not finite.any():
        return float("nan")
    rate = np.linalg.norm(rec.gyro_rad_s, axis=1) if rec.gyro_rad_s is not None else None
    with np.errstate(invalid="ignore"):
        still = finite & (rate < STILL_GYRO_RAD_S) if rate is not None else np.zeros_like(finite)
        near_standard = finite & (np.abs(norm / STANDARD_GRAVITY_MPS2 - 1.0) <= ACCEL_SCALE_TOLERANCE)
    if still.sum() >= 20:
        return float(np.median(norm[still]))
    if near_standard.sum() >= 20:
        return float(np.median(norm[near_standard]))
    return float(np.median(norm[finite]))


def quasi_static_mask(rec: Recording) -> np.ndarray:
    """Samples where the accelerometer measures gravity only: |a| near g and low rotation rate."""
    if rec.accel_mps2 is None:
        return np.zeros(len(rec), dtype=bool)
    norm = np.linalg.norm(rec.accel_mps2, axis=1)
    finite = np.isfinite(norm)
    if not finite.any():
        return finite
    g = recording_gravity(rec)
    rate = np.linalg.norm(rec.gyro_rad_s, axis=1) if rec.gyro_rad_s is not None else None
    with np.errstate(invalid="ignore"):
        mask = finite & (np.abs(norm - g) <= STATIC_ACCEL_TOLERANCE * g)
        if rate is not None:
            mask &= ~(rate > STATIC_GYRO_RAD_S)
    return mask


def require_samples(rec: Recording, minimum: int, model: str) -> None:
    """FitRefused (exit 3) when fewer than ``minimum`` usable samples are left: the input is readable, the data
    just cannot support the model -- a refusal, like poor coverage, not an input error."""
    if len(rec) < minimum:
        dropped = ", ".join(f"{v} {k}" for k, v in rec.dropped.items())
        extra = f" after dropping {dropped}" if dropped else ""
        raise FitRefused(f"only {len(rec)} usable samples{extra}; the {model} model needs at least {minimum}: "
                         "record longer while rotating the sensor through all orientations")
