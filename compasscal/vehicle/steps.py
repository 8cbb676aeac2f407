"""The steps of the vehicle workflow: the bench step, level readings, turn coverage, covariance, soft-iron check.

Conventions are those of the rest of compasscal: raw ``m = D b + o + noise``, calibration ``b = W (m - o)``, body axes
FRD, specific force ``f = R^T (0, 0, -g)`` so the body's "down" is ``g_hat = -f / |f|``. Offsets are additive in the
raw readings: the vehicle's hard iron adds to the sensor's own bias, ``o_total = o_sensor + o_vehicle``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..core.errors import FitRefused, InputError
from ..geometry.attitude import tilt_deg_about
from ..geometry.solvers import circle_fit, numeric_jacobian
from ..estimators.gravity import Prepared, level_basis
from ..estimators.gravity import prepare as prepare_recording
from ..pipeline import CalibrationRun, run_calibration, run_joint_or_full
from ..data.preprocess import too_few_samples
from ..data.recording import Recording

#: a "level" recording may be tilted at most this much (deg) -- beyond it the user's claim of level is wrong
LEVEL_MAX_TILT_DEG = 10.0
#: the paper's method assumes level poses; above this tilt (deg) it warns of the bias it causes
LEVEL_WARN_TILT_DEG = 1.0
#: the turn must cover at least this much heading (deg)
MIN_TURN_DEG = 360.0
#: minimum samples of a level recording and of a turn
MIN_LEVEL_SAMPLES = 10
MIN_TURN_SAMPLES = 50
#: the bench recording must hit at least this share of the ~100 equal-area cells of field directions
BENCH_MIN_COVERAGE = 0.25
#: turn field-strength scatter above this multiple of what the bench noise predicts reveals vehicle soft iron
SOFT_IRON_SCATTER_RATIO = 1.5
#: gyro and magnetometer heading spans that disagree by more than this share are reported
SPAN_DISAGREEMENT = 0.3
#: a fitted horizontal ellipse whose principal scales differ by more than this factor is implausible (real soft iron
#: stays well below 3:1; compasscal.pipeline refuses condition numbers above 10)
MAX_SCALE_RATIO = 3.0

STEP_NAMES = {"bench": "step 1 (--bench)", "bench_level": "step 2 (--bench-level)", "turn": "step 3 (--turn)",
              "vehicle_level": "step 4 (--vehicle-level)", "reference": "check (--reference)"}


# ---------------------------------------------------------------------------------------------------- data
def prepare(name: str, rec: Recording | None) -> Prepared | None:
    """``gravity.prepare`` with the step's name in its messages."""
    return prepare_recording(name, rec, label=STEP_NAMES.get(name, name))




# ---------------------------------------------------------------------------------------------------- bench
@dataclass
class Bench:
    """Step (1): the compass module off the vehicle, rotated through all orientations."""

    run: CalibrationRun
    offset: np.ndarray          # the sensor's own bias o_s (raw units)
    matrix: np.ndarray          # W (scale factors, soft iron of the module, non-orthogonality[, rotation])
    field_strength: float       # F in calibrated units
    frame: str
    dip_deg: float | None
    dip_std_deg: float | None
    noise_std_raw: float        # per-axis raw noise estimated from the bench residuals
    covariance: np.ndarray | None  # 12x12 (o_s, W)
    coverage_pct: float

    @property
    def units(self) -> str:
        return self.run.calibration.units

    def theta(self) -> np.ndarray:
        """Bench parameters that later steps depend on: (o_s, W row-major, dip_deg) -- 13 numbers."""
        return np.concatenate([self.offset, self.matrix.ravel(), [self.dip_deg if self.dip_deg is not None else 0.0]])

    def theta_covariance(self) -> np.ndarray:
        cov = np.zeros((13, 13))
        if self.covariance is not None:
            cov[:12, :12] = self.covariance
        if self.dip_std_deg is not None:
            cov[12, 12] = self.dip_std_deg ** 2
        return cov


def bench_step(prep: Prepared, *, model: str = "full") -> Bench:
    step = STEP_NAMES["bench"]
    try:
        # "full": the joint fit where its rotation holds up, else the magnetometer-only one (as before issue 12,
        # when --model full meant that; it now means magnetometer-only)
        run = run_joint_or_full(prep.recording) if model == "full" else run_calibration(prep.recording, model=model)
    except FitRefused as err:
        raise FitRefused(f"{step}: the module must be rotated through all orientations off the vehicle; {err}") \
            from None
    except InputError as err:
        raise InputError(f"{step}: {err}") from None
    cov_pct = 100.0 * (run.coverage.field_fraction if run.coverage is not None else 1.0)
    if run.coverage is not None and cov_pct < 100 * BENCH_MIN_COVERAGE:
        missing = run.coverage.missing_attitudes or run.coverage.missing_field_regions
        hint = f" (missing: {', '.join(missing)})" if missing else ""
        raise FitRefused(f"{step}: the module was rotated through only {cov_pct:.0f}% of field directions{hint}; "
                         f"need >= {100 * BENCH_MIN_COVERAGE:.0f}% for its scale factors -- turn it about all three "
                         "axes, including upside down")
    if run.calibration.model == "identity":
        # the input kept as it stands has no covariance (its maker's parameters' uncertainty is unknown): the later
        # steps would state the bench's part of their uncertainty as 0
        raise FitRefused(f"{step}: auto kept the bench recording as it stands (already calibrated), whose "
                         "parameters' uncertainty is unknown, so the vehicle's would be understated; use "
                         "--bench-model full or axis")
    fit = run.fit
    cal = run.calibration
    W = cal.matrix
    dip = fit.dip_deg
    dip_std = fit.info.get("dip_std_deg") if fit.dip_deg is not None else None
    bp = prepare("bench", run.recording)
    assert bp is not None  # prepared from a recording
    if dip is None and bp.has_gravity:
        c = cal.apply(bp.mag[bp.gravity_rows()])
        d = bp.down_rows[bp.gravity_rows()]
        dips = np.degrees(np.arcsin(np.clip(np.sum(c * d, 1) / np.linalg.norm(c, axis=1), -1, 1)))
        dip = float(np.median(dips))
        dip_std = float(np.std(dips) / math.sqrt(max(dips.size, 1)))
    calibrated = cal.apply(bp.mag)
    r = np.linalg.norm(calibrated, axis=1) - cal.field_strength
    u = calibrated / np.linalg.norm(calibrated, axis=1, keepdims=True)
    gain = np.sqrt(np.mean(np.sum((u @ W) ** 2, axis=1)))  # |W^T u|: raw noise -> radial residual
    dof = max(r.size - fit.n_params, 1)
    sigma_raw = float(np.sqrt(np.sum(r * r) / dof) / gain)
    return Bench(run=run, offset=cal.offset.copy(), matrix=W.copy(), field_strength=float(cal.field_strength),
                 frame=cal.frame, dip_deg=None if dip is None else float(dip),
                 dip_std_deg=None if dip_std is None else float(dip_std), noise_std_raw=sigma_raw,
                 covariance=cal.covariance, coverage_pct=cov_pct)


# ---------------------------------------------------------------------------------------------------- level
@dataclass
class Level:
    """A level pose: its Z reading read heading-independently (``(W m)_z``, see ``level_step``) and its tilt."""

    name: str
    n: int
    z_corrected: float          # mean of (W m)_z -- heading-independent when level
    z_corrected_std: float      # standard error of that mean
    z_raw: float                # mean raw m_z (the paper's Hz)
    tilt_mean_deg: float | None
    tilt_max_deg: float | None


def level_step(prep: Prepared, W: np.ndarray | None, *, max_tilt_deg: float = LEVEL_MAX_TILT_DEG) -> Level:
    """Check that a recording is level and read its Z.

    Hz1 and Hz2 must be read the same, heading-independent way. The raw z reading of a level compass depends on the
    heading whenever W mixes horizontal components into z (non-orthogonality, soft iron); ``(W m)_z = b_z + (W o)_z``
    does not (``b_z = F sin(dip)`` when level), so the Z hard iron is the difference of the two ``(W m)_z`` means.
    """
    step = STEP_NAMES[prep.name]
    n = len(prep.recording)
    if n < MIN_LEVEL_SAMPLES:
        raise too_few_samples(n, MIN_LEVEL_SAMPLES, f"the {step} step", "record the level pose for longer")
    tilt_mean = tilt_max = None
    if prep.has_gravity:
        d = prep.down_rows[prep.gravity_rows()]
        mean = d.mean(axis=0)
        tilt_mean = float(tilt_deg_about(mean[None, :])[0])
        tilt_max = float(tilt_deg_about(d).max())
        if tilt_mean > max_tilt_deg:
            raise FitRefused(f"{step}: the 'level' recording is tilted {tilt_mean:.1f} deg from level (at most "
                             f"{max_tilt_deg:g} deg accepted); set the {'module' if prep.name == 'bench_level' else 'vehicle'} "
                             "level (or check --accel-axes)")
    u = prep.mag @ (np.eye(3) if W is None else W).T
    zc = u[:, 2]
    return Level(name=prep.name, n=n, z_corrected=float(zc.mean()), z_corrected_std=float(zc.std() / math.sqrt(n)),
                 z_raw=float(prep.mag[:, 2].mean()), tilt_mean_deg=tilt_mean, tilt_max_deg=tilt_max)


# ---------------------------------------------------------------------------------------------------- turn
@dataclass
class TurnCoverage:
    span_deg: float
    source: str                 # "gyro" or "magnetometer"
    mag_span_deg: float
    gyro_span_deg: float | None
    tilt_max_deg: float | None
    notes: list[str] = field(default_factory=list)


def horizontal_points(prep: Prepared, W: np.ndarray | None) -> np.ndarray:
    """(N, 2): the (W-corrected) readings projected on the mean horizontal plane."""
    u = prep.mag @ (np.eye(3) if W is None else W).T
    return u @ level_basis(prep)[:2].T


def turn_coverage(prep: Prepared, W: np.ndarray | None) -> TurnCoverage:
    """Unwrapped heading span of a turn: from the gyro's yaw-rate integral when there is one, else from the
    direction of the horizontal field about the centre of its circle."""
    step = STEP_NAMES[prep.name]
    rec = prep.recording
    if len(rec) < MIN_TURN_SAMPLES:
        raise too_few_samples(len(rec), MIN_TURN_SAMPLES, f"the {step} step",
                              "drive the vehicle through a full turn")
    xy = horizontal_points(prep, W)
    centre, _, _ = circle_fit(xy)
    ang = np.unwrap(np.arctan2(xy[:, 1] - centre[1], xy[:, 0] - centre[0]))
    mag_span = float(np.degrees(ang.max() - ang.min()))
    gyro_span = None
    notes: list[str] = []
    if rec.gyro_rad_s is not None and rec.t_s is not None and np.isfinite(rec.gyro_rad_s).all(axis=1).mean() > 0.9:
        basis = level_basis(prep)
        if prep.down is not None:
            down = np.where(np.isfinite(prep.down), prep.down, basis[2])
        else:
            down = np.broadcast_to(basis[2], rec.gyro_rad_s.shape)
        rate = np.nan_to_num(np.sum(rec.gyro_rad_s * down, axis=1))
        dt = np.diff(rec.t_s, prepend=rec.t_s[0])
        dt = np.where((dt > 0) & np.isfinite(dt), dt, 0.0)
        yaw = np.cumsum(rate * dt)
        gyro_span = float(np.degrees(yaw.max() - yaw.min()))
    tilt_max = float(tilt_deg_about(prep.down_rows[prep.gravity_rows()]).max()) if prep.has_gravity else None
    source, span = "magnetometer", mag_span
    if gyro_span is not None:
        if abs(gyro_span - mag_span) > SPAN_DISAGREEMENT * max(mag_span, 1.0):
            notes.append(f"{step}: the gyro integrates to {gyro_span:.0f} deg of heading but the field direction "
                         f"turns {mag_span:.0f} deg (gyro units, --gyro-units, or a disturbed field?); using the "
                         "field direction")
        else:
            source, span = "gyro", gyro_span
    return TurnCoverage(span_deg=span, source=source, mag_span_deg=mag_span, gyro_span_deg=gyro_span,
                        tilt_max_deg=tilt_max, notes=notes)


def require_turn(cov: TurnCoverage, name: str = "turn") -> None:
    if cov.span_deg < MIN_TURN_DEG:
        raise FitRefused(f"{STEP_NAMES[name]}: the turn covers only {cov.span_deg:.0f} deg of heading (from the "
                         f"{cov.source}); need >= {MIN_TURN_DEG:.0f}: turn the vehicle through at least one full "
                         "circle on the ground")


# ---------------------------------------------------------------------------------------------------- solvers


def bench_propagation(core: Callable[[np.ndarray], np.ndarray], bench: Bench) -> np.ndarray:
    """Covariance that the bench's parameter uncertainty (o_s, W, dip) adds to ``core(theta)`` (an offset, 3)."""
    theta = bench.theta()
    cov = bench.theta_covariance()
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    steps = np.where(std > 0, np.maximum(std, 1e-9 * (np.abs(theta) + 1)), 0.0)
    J = numeric_jacobian(core, theta, steps)
    return J @ cov @ J.T


def full_covariance(offset_cov: np.ndarray, J_theta: np.ndarray | None, bench: Bench | None,
                    matrix_cov: np.ndarray | None = None) -> np.ndarray:
    """12x12 covariance of (offset, W row-major) for the calibration file."""
    cov = np.zeros((12, 12))
    cov[:3, :3] = offset_cov
    if bench is not None and bench.covariance is not None:
        cov[3:, 3:] = bench.covariance[3:, 3:]
        if J_theta is not None:
            # cross-covariance of the new offset with the bench W (offset depends on W through J_theta)
            cov_t = bench.theta_covariance()
            cross = J_theta @ cov_t[:, 3:12]
            cov[:3, 3:] = cross
            cov[3:, :3] = cross.T
    if matrix_cov is not None:
        cov[3:, 3:] = matrix_cov
    return cov


def soft_iron_check(mag: np.ndarray, offset: np.ndarray, W: np.ndarray, F: float, sigma_raw: float,
                    name: str = "turn", horizontal: float | None = None) -> tuple[dict[str, Any], str | None]:
    """Field-strength scatter over the vehicle recordings against what the bench noise predicts.

    |b| does not depend on attitude, so a scatter beyond noise means the vehicle distorts the field (soft iron, or
    a disturbance that changes with heading) -- which neither the paper's method nor a hard-iron fit can correct."""
    c = (mag - offset) @ W.T
    rho = np.linalg.norm(c, axis=1)
    u = c / rho[:, None]
    predicted = sigma_raw * float(np.sqrt(np.mean(np.sum((u @ W) ** 2, axis=1))))
    observed = float(np.std(rho))
    ratio = observed / predicted if predicted > 0 else float("inf")
    out = {"field_scatter": observed, "field_scatter_pct": 100 * observed / F, "predicted_scatter": predicted,
           "scatter_ratio": ratio}
    warn = None
    if ratio > SOFT_IRON_SCATTER_RATIO and len(rho) >= 30:
        excess = math.sqrt(max(observed ** 2 - predicted ** 2, 0.0))
        # a horizontal soft-iron term eps changes |b| by ~eps H cos(2 psi) (std eps H / sqrt 2) and the heading by ~eps
        out["soft_iron_heading_deg"] = float(np.degrees(math.sqrt(2.0) * excess / (horizontal or F)))
        warn = (f"{STEP_NAMES[name]}: the field strength scatters {observed:.3g} ({100 * observed / F:.2g}% of F) "
                f"over the turn while the bench noise predicts {predicted:.3g}: the vehicle distorts the field "
                f"(soft iron), which this method cannot see or correct (roughly "
                f"{out['soft_iron_heading_deg']:.1f} deg of heading error remains); if the vehicle can be rotated "
                "fully, calibrate it mounted ('compasscal calibrate')")
    return out, warn
