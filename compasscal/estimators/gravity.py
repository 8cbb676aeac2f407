"""Gravity directions of a recording: the body's "down" from quasi-static accelerometer samples, and for a turn
the choice between per-sample tilt and one mean level frame (layer 2).

Specific force ``f = R^T (0, 0, -g)``, so the body's "down" is ``g_hat = -f / |f|``; only quasi-static samples
(``preprocess.quasi_static_mask``) measure it. A ground vehicle's accelerations (centripetal while circling) fake
tilt, which per-sample gravity would turn into heading error: ``turn_gravity`` detects that and uses the mean level
frame of the samples that stand still instead. Used by the vehicle workflow and by ``heading --tilt mean``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..geometry.attitude import level_frame_from_down, robust_relative_spread, tilt_deg_about
from ..core.limits import ASSUMED_LEVEL_STD_RAD, DYNAMIC_SHARE
from ..data.preprocess import clean, quasi_static_mask
from ..data.recording import Recording

#: percentile of the tilt about the mean frame that describes a recording's spread (a percentile, not the maximum:
#: accelerations fake brief tilts)
LEVEL_FRAME_TILT_PERCENTILE = 90.0

#: a turn is "dynamic" (per-sample tilt from the accelerometer unreliable) when more than ``limits.DYNAMIC_SHARE`` of
#: its samples is not quasi-static (|accel| off g: the vehicle accelerates), or when the lateral specific force follows the yaw rate (centripetal a = v omega) with at least this
#: correlation over the quasi-static samples -- the |accel| test cannot see a horizontal acceleration of ~0.2 g
#: (|f| = g sqrt(1 + 0.2^2) is within 2 % of g), which tilts the apparent gravity by ~11 deg
DYNAMIC_CORRELATION = 0.5
#: ... and that correlation means at least this much apparent tilt (deg) at the 90th percentile of the yaw rate
DYNAMIC_MIN_TILT_DEG = 1.0
#: the mean level frame of a dynamic turn uses quasi-static samples that also do not turn (|yaw rate| below this,
#: rad/s): while circling, even "quasi-static" samples carry centripetal acceleration
LEVEL_FRAME_MAX_RATE = 0.02
#: ... when at least this many such samples exist (else every quasi-static sample, with a note)
LEVEL_FRAME_MIN_SAMPLES = 20


@dataclass
class Prepared:
    """A cleaned recording with its gravity directions (NaN rows where not quasi-static or no accelerometer)."""

    name: str
    recording: Recording
    down: np.ndarray | None
    static: np.ndarray
    notes: list[str] = field(default_factory=list)

    @property
    def mag(self) -> np.ndarray:
        return self.recording.mag

    @property
    def has_gravity(self) -> bool:
        return self.down is not None and bool(np.isfinite(self.down).all(axis=1).any())

    @property
    def down_rows(self) -> np.ndarray:
        """``down`` as an array: NaN rows where it is unknown (every row without an accelerometer)."""
        return self.down if self.down is not None else np.full((len(self.recording), 3), np.nan)

    def gravity_rows(self) -> np.ndarray:
        if self.down is None:
            return np.zeros(len(self.recording), dtype=bool)
        return np.isfinite(self.down).all(axis=1)


def prepare(name: str, rec: Recording | None, *, label: str | None = None) -> Prepared | None:
    """Clean a recording and take the body's "down" from its quasi-static accelerometer samples.

    ``label`` names the recording in messages (default ``name``)."""
    if rec is None:
        return None
    label = label or name
    if not isinstance(rec, Recording):
        raise InputError(f"{label}: expected a Recording, got {type(rec).__name__}")
    cleaned = clean(rec)
    out = cleaned.recording
    if len(out) == 0:
        raise InputError(f"{label}: no usable magnetometer samples in {rec.source or name}")
    down = None
    static = np.zeros(len(out), dtype=bool)
    if out.accel_mps2 is not None:
        static = quasi_static_mask(out)
        a = out.accel_mps2
        norm = np.linalg.norm(a, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            down = -a / norm
        down[~static | ~np.isfinite(norm[:, 0]) | (norm[:, 0] <= 0)] = np.nan
    return Prepared(name=name, recording=out, down=down, static=static, notes=list(cleaned.notes))


def accel_direction_noise(prep: Prepared) -> float:
    """Tangential noise of the gravity direction (rad) from the robust spread of |accel| on quasi-static rows."""
    rec = prep.recording
    if rec.accel_mps2 is None:
        return 0.0
    norm = np.linalg.norm(rec.accel_mps2[prep.static], axis=1)
    norm = norm[np.isfinite(norm)]
    if norm.size < 5:
        return 0.01
    return max(robust_relative_spread(norm), 1e-4)


@dataclass
class TurnGravity:
    """Which gravity directions a turn fit may use.

    ``mode`` "per-sample": each quasi-static sample's own accelerometer direction (NaN rows: no gravity residual);
    "mean level frame": the mean direction of the quasi-static (not turning) samples for every sample, because the
    vehicle's accelerations make per-sample tilt worse than a constant frame; "assumed level": no accelerometer."""

    mode: str
    down: np.ndarray            # (N, 3) in body axes, NaN rows where no gravity enters the fit
    frame: np.ndarray           # (3, 3) rows: horizontal x, horizontal y, mean down (body axes)
    sigma_rad: float            # per-sample uncertainty of the direction used (rad)
    n_frame: int                # samples that define the mean frame
    frame_std_rad: float        # 1-sigma uncertainty of the mean frame itself (rad)
    reasons: list[str] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> str:
        if self.mode == "per-sample":
            return "gravity per sample from the accelerometer (quasi-static samples only)"
        if self.mode == "assumed level":
            return "no accelerometer: the turn is assumed level"
        return (f"gravity from the mean level frame of {self.n_frame} quasi-static samples for every sample "
                f"(per-sample tilt unreliable: {'; '.join(self.reasons)})")


def turn_gravity(prep: Prepared, mode: str = "auto") -> TurnGravity:
    """Decide between per-sample gravity and the mean level frame for a turn (see ``TurnGravity``).

    ``mode``: "auto" (decide from the data), "per-sample" or "mean" (force one, for comparisons)."""
    if mode not in ("auto", "per-sample", "mean"):
        raise InputError(f"gravity mode must be auto, per-sample or mean, got {mode!r}")
    n = len(prep.recording)
    if not prep.has_gravity:
        return TurnGravity("assumed level", np.tile([0.0, 0.0, 1.0], (n, 1)), np.eye(3), ASSUMED_LEVEL_STD_RAD, 0,
                           ASSUMED_LEVEL_STD_RAD)
    rows = prep.gravity_rows()
    rec = prep.recording
    frame0 = level_basis(prep)
    reasons: list[str] = []
    info: dict[str, Any] = {"n_quasi_static": int(rows.sum()), "n_samples": n}
    share = 1.0 - rows.sum() / n
    info["non_static_share"] = float(share)
    if share > DYNAMIC_SHARE:
        reasons.append(f"{100 * share:.0f}% of the samples are not quasi-static (|accel| off g)")
    rate = None
    if rec.gyro_rad_s is not None and np.isfinite(rec.gyro_rad_s).all(axis=1).mean() > 0.9:
        rate = np.nan_to_num(rec.gyro_rad_s @ frame0[2])
        accel = rec.accel_mps2
        assert accel is not None  # quasi-static rows come from an accelerometer
        g = float(np.median(np.linalg.norm(accel[rows], axis=1)))
        lateral = np.nan_to_num(accel @ frame0[1]) / g
        sel = rows & np.isfinite(lateral)
        if sel.sum() >= 10 and np.std(rate[sel]) > 0 and np.std(lateral[sel]) > 0:
            corr = float(np.corrcoef(lateral[sel], rate[sel])[0, 1])
            slope = float(np.polyfit(rate[sel], lateral[sel], 1)[0])
            tilt_at = float(np.degrees(abs(slope) * np.percentile(np.abs(rate[sel]), 90)))
            info.update(lateral_rate_correlation=corr, apparent_tilt_from_turning_deg=tilt_at)
            if abs(corr) > DYNAMIC_CORRELATION and tilt_at > DYNAMIC_MIN_TILT_DEG:
                reasons.append(f"the lateral acceleration follows the yaw rate (correlation {corr:+.2f}, "
                               f"~{tilt_at:.1f} deg of apparent tilt: centripetal acceleration)")
    d = prep.down_rows[rows]
    if mode == "mean" and not reasons:
        reasons.append("forced by the caller")
    if mode == "per-sample" or (mode == "auto" and not reasons):
        info["ignored_reasons"] = reasons
        spread = tilt_deg_about(d, frame0[2])
        sigma = max(accel_direction_noise(prep), 1e-4)
        info["tilt_about_mean_p90_deg"] = float(np.percentile(spread, LEVEL_FRAME_TILT_PERCENTILE))
        return TurnGravity("per-sample", prep.down_rows.copy(), frame0, sigma, int(rows.sum()),
                           sigma / math.sqrt(max(rows.sum(), 1)), [], info)
    frame_rows = rows.copy()
    extrapolated = None
    if rate is not None:
        calm = rows & (np.abs(rate) < LEVEL_FRAME_MAX_RATE)
        if calm.sum() >= LEVEL_FRAME_MIN_SAMPLES:
            frame_rows = calm
        elif np.std(rate[rows]) > 0:
            # the vehicle hardly ever stood still: the quasi-static directions regressed on the yaw rate, taken at
            # zero rate (the centripetal part grows with the rate); uncertain by half its distance from the plain mean
            X = np.column_stack([np.ones(int(rows.sum())), rate[rows]])
            coef, *_ = np.linalg.lstsq(X, prep.down_rows[rows], rcond=None)
            extrapolated = coef[0] / np.linalg.norm(coef[0])
            plain = prep.down_rows[rows].mean(axis=0)
            gap = float(np.radians(tilt_deg_about(extrapolated[None, :], plain)[0]))
            info["level_frame_note"] = (f"only {int(calm.sum())} quasi-static samples without turning: the level "
                                        "frame is extrapolated to zero yaw rate from the turning samples (uncertain "
                                        f"by {math.degrees(gap / 2):.1f} deg); record the vehicle standing still "
                                        "before the turn")
            info["level_frame_extrapolation_gap_deg"] = math.degrees(gap)
    mean = prep.down_rows[frame_rows].mean(axis=0) if extrapolated is None else extrapolated
    frame = level_frame_from_down(mean)
    spread = np.radians(tilt_deg_about(prep.down_rows[frame_rows], frame[2]))
    # per sample: the vehicle's real tilt about the mean; the frame itself: that spread over sqrt(n), at least the
    # accelerometer's own calibration (~0.2 deg)
    sigma = max(float(np.sqrt(np.mean(spread ** 2))), accel_direction_noise(prep))
    frame_std = max(sigma / math.sqrt(frame_rows.sum()), math.radians(0.2))
    if extrapolated is not None:
        frame_std = max(frame_std, math.radians(info["level_frame_extrapolation_gap_deg"]) / 2)
        sigma = max(float(np.sqrt(np.mean(np.radians(tilt_deg_about(prep.down_rows[calm], frame[2])) ** 2)))
                    if calm.sum() >= 2 else 0.0, accel_direction_noise(prep), math.radians(0.5))
    info.update(n_level_frame=int(frame_rows.sum()),
                tilt_of_all_quasi_static_deg=float(np.percentile(tilt_deg_about(d, frame[2]),
                                                                 LEVEL_FRAME_TILT_PERCENTILE)))
    return TurnGravity("mean level frame", np.tile(frame[2], (n, 1)), frame, sigma, int(frame_rows.sum()),
                       frame_std, reasons, info)


def level_basis(prep: Prepared) -> np.ndarray:
    """Rows: two horizontal axes and the mean down direction, in body axes (body x, y, z without gravity)."""
    if not prep.has_gravity:
        return np.eye(3)
    return level_frame_from_down(prep.down_rows[prep.gravity_rows()].mean(axis=0))


__all__ = ["Prepared", "prepare", "accel_direction_noise", "TurnGravity", "turn_gravity", "level_basis",
           "LEVEL_FRAME_TILT_PERCENTILE"]
