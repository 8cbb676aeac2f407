"""Gravity directions of a recording: the body's "down" from quasi-static accelerometer samples, and for a turn
the choice between per-sample tilt and one mean level frame (layer 2).

Specific force ``f = R^T (0, 0, -g)``, so the body's "down" is ``g_hat = -f / |f|``; only quasi-static samples
(``preprocess.quasi_static_mask``) measure it. A ground vehicle's accelerations (centripetal while circling) fake
tilt, which per-sample gravity would turn into heading error: ``turn_gravity`` detects that and uses the mean level
frame of the samples that stand still instead. Used by the vehicle workflow and by ``heading --tilt mean``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..core.errors import FitRefused, InputError
from ..geometry.attitude import level_frame_from_down, robust_relative_spread, tilt_deg_about
from ..core.limits import ASSUMED_LEVEL_STD_RAD, DYNAMIC_SHARE
from ..data.preprocess import clean, quasi_static_mask, too_few_samples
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
    if len(out) == 0:   # the one "too few samples" refusal (exit 3), as calibrate's
        dropped = ", ".join(f"{v} {k}" for k, v in cleaned.dropped.items())
        raise too_few_samples(0, 1, f"{label} ({rec.source or name})", "record it again",
                              f" after dropping {dropped}" if dropped else "")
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


def block_se(x: np.ndarray, blocks: int = 20) -> tuple[float, float]:
    """Standard error of the mean of a correlated series from the spread of ``blocks`` consecutive block means, and
    the variance inflation over white noise (>= 1): a vehicle's field and motion change slowly, residuals are not
    white."""
    x = np.asarray(x, dtype=float)
    n = x.size
    white = float(np.std(x) / math.sqrt(max(n, 1)))
    if n < 4 * blocks:
        return white, 1.0
    means = np.array([b.mean() for b in np.array_split(x, blocks)])
    se = float(np.std(means, ddof=1) / math.sqrt(blocks))
    return max(se, white), max((se / white) ** 2 if white > 0 else 1.0, 1.0)


# ---------------------------------------------------------------------------------------------- rotation axis
#: a vehicle turning on the ground rotates about the ground's normal: the gyro's rotation axis while turning is the
#: normal of the plane in which the turn's field readings lie (the frame the horizontal ellipse must be fitted in),
#: untouched by the centripetal and longitudinal accelerations that tilt the accelerometer's gravity, and it
#: includes the body's roll in the turn. Taken from the samples turning faster than GYRO_FRAME_MIN_RATE_RAD_S when
#: there are at least GYRO_FRAME_MIN_SAMPLES of them.
GYRO_FRAME_MIN_RATE_RAD_S = 0.05
GYRO_FRAME_MIN_SAMPLES = 50
#: the gyro axis is not trusted to better than this (scale-factor and axis-alignment errors of a MEMS gyro)
GYRO_FRAME_MIN_STD_RAD = math.radians(0.2)
#: a gyro bias b across the axis tilts a plain mean axis by b / rate (0.005 rad/s at a car's 0.3 rad/s: 1 deg,
#: coherently when every circle turns the same way). It is removed by regressing the gyro on the yaw rate (slope:
#: the axis, intercept: the bias across it), which needs the rate to vary: samples standing or driving straight, or
#: circles both ways. Measured directly where the vehicle stands still (GYRO_FRAME_MIN_SAMPLES quasi-static samples
#: below LEVEL_FRAME_MAX_RATE); else by the regression unless the relative rate spread std/|mean| is below this, where
#: the two are not told apart and the plain mean is used (said in the result)
GYRO_BIAS_MIN_RATE_SPREAD = 0.3
#: the accelerometer's mean gravity over the turning samples may differ from the gyro's rotation axis by this much
#: before the accelerometer is taken to feel the vehicle's acceleration: a MEMS accelerometer's direction is good to
#: ~0.3 deg and the gyro axis to GYRO_FRAME_MIN_STD_RAD; a steady 0.25 m/s^2 of centripetal acceleration (a car at
#: 5 m/s on a 100 m circle) already tilts it by 1.5 deg. Body roll in a turn tilts both alike and does not count.
GYRO_ACCEL_DISAGREE_DEG = 1.5


@dataclass
class RotationAxis:
    """The gyro's rotation axis while turning, in body axes, pointing down."""

    down: np.ndarray
    turning: np.ndarray          # the samples turning faster than GYRO_FRAME_MIN_RATE_RAD_S
    bias_rad_s: np.ndarray       # gyro bias across the axis that was removed (zeros when not estimable)
    std_rad: float               # 1-sigma of the axis direction (at least GYRO_FRAME_MIN_STD_RAD)
    bias_removed: bool
    bias_source: str             # "at rest", "regression on the yaw rate" or "none"
    #: the part of std_rad measured from the turn (the rest, up to GYRO_FRAME_MIN_STD_RAD, is the gyro's assumed
    #: axis alignment: the turn cannot measure it)
    measured_std_rad: float = 0.0
    #: the removed bias's variance per axis ((rad/s)^2; 0 where none was removed): it tilts the axis of each
    #: direction of turning by db / rate, opposite ways for the two directions
    bias_var: float = 0.0


def rotation_axis(prep: Prepared, down_hint: np.ndarray) -> RotationAxis | None:
    """The rotation axis of a turn from the gyro, its bias across the axis removed where the yaw rate varies
    (``GYRO_BIAS_MIN_RATE_SPREAD``); None without a gyro or with fewer than GYRO_FRAME_MIN_SAMPLES turning samples."""
    w = prep.recording.gyro_rad_s
    if w is None:
        return None
    ok = np.isfinite(w).all(axis=1)
    hint = np.asarray(down_hint, dtype=float) / np.linalg.norm(down_hint)
    rate = np.where(ok, np.nan_to_num(w) @ hint, 0.0)
    turning = ok & (np.abs(rate) > GYRO_FRAME_MIN_RATE_RAD_S)
    if turning.sum() < GYRO_FRAME_MIN_SAMPLES:
        return None
    # plain mean axis of the turning samples (each turned to point down)
    axis = (w[turning] * np.sign(rate[turning])[:, None]).sum(axis=0)
    axis /= np.linalg.norm(axis)
    bias = np.zeros(3)
    rest = ok & prep.static & (np.linalg.norm(np.nan_to_num(w), axis=1) < LEVEL_FRAME_MAX_RATE)
    r_ok = rate[ok]
    spread = float(np.std(r_ok) / max(abs(float(np.mean(r_ok))), 1e-12))
    how = "none"
    bias_var = 0.0      # the removed bias's variance per axis
    if rest.sum() >= GYRO_FRAME_MIN_SAMPLES:
        # standing (or driving straight): the gyro reads its bias, measured directly
        bias, how = w[rest].mean(axis=0), "at rest"
        bias_var = float(np.mean(np.var(w[rest], axis=0))) / int(rest.sum())
    elif spread >= GYRO_BIAS_MIN_RATE_SPREAD:
        # w = rate * axis + b_perp (rate = w . axis includes the bias along the axis): slope and intercept per axis.
        # Body roll tilts the axis the other way in a left turn than in a right one, which this model does not
        # have; it is only used without samples at rest
        for _ in range(3):
            X = np.column_stack([w[ok] @ axis, np.ones(int(ok.sum()))])
            coef, *_ = np.linalg.lstsq(X, w[ok], rcond=None)
            new = coef[0] / np.linalg.norm(coef[0])
            axis = new if new @ hint >= 0 else -new
            bias = coef[1]
        res = w[ok] - X @ coef
        bias_var = float(np.mean(np.mean(res ** 2, axis=0)) * np.linalg.inv(X.T @ X)[1, 1])
        how = "regression on the yaw rate"
    if how != "none":
        for _ in range(2):
            bias = bias - (bias @ axis) * axis     # along the axis a bias only changes the rate, not the axis
            axis = ((w[turning] - bias) * np.sign(rate[turning])[:, None]).sum(axis=0)
            axis /= np.linalg.norm(axis)
    axes = (w[turning] - bias) * np.sign(rate[turning])[:, None]
    tilt = np.radians(tilt_deg_about(axes, axis))          # roll/pitch rates (bumps) about the turn axis
    n_eff = max(turning.sum() / block_se(tilt)[1], 1.0)
    std = float(np.sqrt(np.mean(tilt ** 2)) / math.sqrt(n_eff))
    if how != "none":
        std = _axis_std(axes, axis, turning, rate[turning], bias_var)
    return RotationAxis(down=axis, turning=turning, bias_rad_s=bias, std_rad=max(std, GYRO_FRAME_MIN_STD_RAD),
                        bias_removed=how != "none", bias_source=how, measured_std_rad=std, bias_var=bias_var)


def _axis_std(axes: np.ndarray, axis: np.ndarray, turning: np.ndarray, rate: np.ndarray, bias_var: float) -> float:
    """1-sigma (rad, per horizontal axis) of the rotation axis ``sum(w s) / sum(|rate|)`` (``axes``: the turning
    samples' bias-free rates w s, s the sign of their ``rate``): the gyro's own noise across the axis, from the differences of
    consecutive samples (a vehicle's roll and pitch are smooth at the sample rate), n sigma^2 / sum(|rate|)^2, and
    the removed bias's error ``bias_var``, which moves it by db sum(s) / sum(|rate|). The roll of circles both ways
    tilts the samples' axes both ways; it moves the fitted centre only as far as the fit weighs the samples unlike
    the gyro's rate (``vehicle.measured_terms``), not as noise. No bias removed: the samples' spread (the caller)."""
    across = axes - np.outer(axes @ axis, axis)
    idx = np.flatnonzero(turning)
    nxt = np.flatnonzero(np.diff(idx) == 1)
    rate_sum = float(np.abs(rate).sum())
    if nxt.size < 2 or rate_sum <= 0:
        return float("inf")
    d = across[nxt + 1] - across[nxt]
    var_sample = float(np.sum(np.mean(d ** 2, axis=0))) / 2.0 / 2.0     # per sample, per horizontal axis
    signs = float(np.sum(np.sign(rate)))
    return float(math.sqrt(len(axes) * var_sample + bias_var * signs ** 2) / rate_sum)


def gyro_level_frame(turn: Prepared, grav: TurnGravity) -> TurnGravity:
    """The level frame from the gyro's rotation axis while turning (``rotation_axis``) wherever the turn uses one
    mean level frame: the turn's field readings lie in the plane normal to that axis, whereas the accelerometer's
    "quasi-static" samples also hold a car braking or speeding up in a straight line (0.5 m/s^2 changes |f| by
    0.1 % but tilts it 3 deg) and miss the body's roll in the turn. Per-sample gravity is kept unless the
    accelerometer's mean gravity over the turning samples disagrees with the axis by more than
    GYRO_ACCEL_DISAGREE_DEG (a steady centripetal acceleration, which turn_gravity's rate correlation cannot see when
    the rate hardly varies). Otherwise (no gyro, too little turning) ``grav`` unchanged."""
    if grav.mode == "assumed level":
        return grav
    found = rotation_axis(turn, grav.frame[2])
    if found is None:
        return grav
    down, turning = found.down, found.turning
    reasons = list(grav.reasons)
    moved = float(tilt_deg_about(down[None, :], grav.frame[2])[0])
    if grav.mode == "per-sample":
        acc = turn.down[turning & np.isfinite(turn.down).all(axis=1)] if turn.down is not None else np.zeros((0, 3))
        if acc.shape[0] < GYRO_FRAME_MIN_SAMPLES:
            return grav
        apart = float(tilt_deg_about(acc.mean(axis=0)[None, :] / np.linalg.norm(acc.mean(axis=0)), down)[0])
        if apart <= GYRO_ACCEL_DISAGREE_DEG:
            return grav
        reasons.append(f"the accelerometer's mean gravity while turning is {apart:.1f} deg from the gyro's rotation "
                       f"axis (more than {GYRO_ACCEL_DISAGREE_DEG:g} deg: it feels the vehicle's acceleration)")
    info = dict(grav.info, level_frame_source="gyro rotation axis", gyro_turning_samples=int(turning.sum()),
                accelerometer_frame_offset_deg=moved, gyro_bias_removed_rad_s=found.bias_rad_s.tolist(),
                gyro_bias_estimated=found.bias_removed, gyro_bias_var_rad2_s2=found.bias_var,
                level_frame_std_deg=math.degrees(found.std_rad),
                level_frame_measured_std_deg=math.degrees(found.measured_std_rad))
    info.pop("level_frame_note", None)
    sigma = grav.sigma_rad if grav.mode == "mean level frame" else max(grav.sigma_rad, math.radians(0.5))
    bias_txt = (f", gyro bias {1e3 * np.linalg.norm(found.bias_rad_s):.1f} mrad/s across it removed "
                f"({found.bias_source})" if found.bias_removed else
                ", gyro bias not separable: no samples at rest and the yaw rate hardly varies")
    reasons.append(f"level frame from the gyro's rotation axis over {int(turning.sum())} turning samples "
                   f"({moved:.1f} deg from the accelerometer's{bias_txt})")
    return replace(grav, mode="mean level frame", down=np.tile(down, (len(turn.recording), 1)),
                   frame=level_frame_from_down(down), frame_std_rad=found.std_rad, sigma_rad=sigma,
                   n_frame=int(turning.sum()), info=info, reasons=reasons)


# ---------------------------------------------------------------------------------------------- readings' plane
#: a level turn's field readings lie in a plane whose normal is W^T n (n: the level frame's down), i.e. n itself when
#: W has no z-horizontal coupling in the level frame (turn-only's model). A vehicle's soft iron, a sensor's
#: non-orthogonality and a tilted mount with unequal axis scales tilt it a few degrees (a phone pitched 60 deg with a
#: 20 % z-scale error: 4 deg); a level frame further than this from the readings' plane is not the frame of these
#: readings (accelerometer or gyro axes that differ from the magnetometer's, or a sensor that moved). Projected from
#: within this angle, a circle's ellipse ratio changes by at most 1 / cos(10 deg) = 1.5 %: the scale-ratio refusal
#: (MAX_SCALE_RATIO, 3x) can then not be faked by a wrong frame
READINGS_PLANE_AGREE_DEG = 10.0
#: the readings count as planar (a level turn) when their smallest principal spread is below this share of the middle
READINGS_PLANAR_MAX = 0.25


def readings_plane(mag: np.ndarray, hint: np.ndarray) -> tuple[np.ndarray, float]:
    """Normal of the plane the readings lie in (smallest principal axis of their scatter, on the side of ``hint``) and
    their flatness (smallest over middle principal spread)."""
    c = mag - mag.mean(axis=0)
    evals, evecs = np.linalg.eigh(c.T @ c / max(len(c), 1))
    normal = evecs[:, 0] if evecs[:, 0] @ hint >= 0 else -evecs[:, 0]
    return normal, float(math.sqrt(max(evals[0], 0.0) / max(evals[1], 1e-300)))


def frame_against_readings(turn: Prepared, grav: TurnGravity) -> TurnGravity:
    """Check the turn's level frame against the plane of its field readings (READINGS_PLANE_AGREE_DEG): keep it when
    they agree; when it is the gyro's axis and the accelerometer's mean frame agrees instead, take that one (the
    gyro's axes differ from the magnetometer's); else refuse, naming both angles and the fix. The tolerance widens by
    the readings' own out-of-plane spread (atan of the flatness); readings that are not planar (READINGS_PLANAR_MAX)
    are not checked."""
    normal, flat = readings_plane(turn.mag, grav.frame[2])
    if flat > READINGS_PLANAR_MAX:
        return grav
    if grav.mode == "assumed level":
        return _assumed_level_against_readings(grav, normal, flat)
    apart = float(tilt_deg_about(grav.frame[2][None, :], normal)[0])
    # readings that wobble out of their plane (a field that changes between circles) define its normal only to about
    # the angle of that wobble: the tolerance widens by it
    tol = READINGS_PLANE_AGREE_DEG + math.degrees(math.atan(flat))
    info = dict(grav.info, readings_plane_offset_deg=apart, readings_plane_tolerance_deg=tol)
    if apart <= tol:
        return replace(grav, info=info)
    accel = turn_gravity(turn, "mean") if grav.info.get("level_frame_source") == "gyro rotation axis" else None
    if accel is not None:
        accel_apart = float(tilt_deg_about(accel.frame[2][None, :], normal)[0])
        if accel_apart <= tol:
            return replace(accel, info=dict(accel.info, readings_plane_offset_deg=accel_apart,
                                            gyro_axis_readings_offset_deg=apart),
                           reasons=accel.reasons + [
                               f"the gyro's rotation axis is {apart:.0f} deg from the plane of the field readings, "
                               f"the accelerometer's frame {accel_apart:.1f} deg: the gyro's axes are not the "
                               "magnetometer's (the gyro follows --accel-axes: check it), so the accelerometer's "
                               "frame is used"])
    src = grav.info.get("level_frame_source", "accelerometer")
    raise FitRefused(f"method turn-only: the level frame (from the {src}) is {apart:.0f} deg from the plane the "
                     f"turn's field readings lie in (more than {tol:.0f} deg: not soft iron); the "
                     "accelerometer/gyro axes are not the magnetometer's, or the sensor moved during the turn: check "
                     "--accel-axes (the gyro follows it), and fix the sensor to the vehicle")


def _assumed_level_against_readings(grav: TurnGravity, normal: np.ndarray, flat: float) -> TurnGravity:
    """No accelerometer: the sensor's z axis is taken as the vertical. A level turn's readings lie in a plane whose
    normal is that axis up to W's z-horizontal coupling (READINGS_PLANE_AGREE_DEG, widened by the readings'
    out-of-plane spread); a plane further off is a banked turn (an aircraft circling at a steady bank) or a sensor
    mounted tilted, which the magnetometer alone cannot take out: refused, naming what measures it. Within it, the
    assumed frame's 1-sigma is at least that angle (coupling and tilt are not told apart without an accelerometer)."""
    apart = float(tilt_deg_about(grav.frame[2][None, :], normal)[0])
    tol = READINGS_PLANE_AGREE_DEG + math.degrees(math.atan(flat))
    if apart > tol:
        raise FitRefused(f"method turn-only: no accelerometer, so the sensor's z axis is taken as the vertical, but the "
                         f"turn's field readings lie in a plane {apart:.0f} deg from the sensor's x-y plane (more than "
                         f"{tol:.0f} deg: not soft iron): the turn was banked, or the sensor is mounted tilted. What "
                         "works: log the vehicle's attitude (roll, pitch, yaw from its INS/AHRS) with the magnetometer "
                         "and run `compasscal flight LOG.csv --lat DEG --lon DEG --date YYYY-MM-DD -o cal.json` (CSV "
                         "columns t, mx, my, mz, roll, pitch, yaw in deg); or log the accelerometer with a level turn "
                         "(a circle on level ground) for turn-only")
    info = dict(grav.info, readings_plane_offset_deg=apart, readings_plane_tolerance_deg=tol)
    return replace(grav, info=info, frame_std_rad=max(grav.frame_std_rad, math.radians(apart)),
                   sigma_rad=max(grav.sigma_rad, math.radians(apart)))


def level_basis(prep: Prepared) -> np.ndarray:
    """Rows: two horizontal axes and the mean down direction, in body axes (body x, y, z without gravity)."""
    if not prep.has_gravity:
        return np.eye(3)
    return level_frame_from_down(prep.down_rows[prep.gravity_rows()].mean(axis=0))


__all__ = ["Prepared", "prepare", "accel_direction_noise", "TurnGravity", "turn_gravity", "level_basis",
           "LEVEL_FRAME_TILT_PERCENTILE", "RotationAxis", "rotation_axis", "gyro_level_frame", "block_se",
           "GYRO_ACCEL_DISAGREE_DEG", "readings_plane", "frame_against_readings",
           "READINGS_PLANE_AGREE_DEG"]
