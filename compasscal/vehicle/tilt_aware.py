"""Tilt-aware: bench W and dip fixed, the vehicle's hard iron by weighted Gauss-Newton over every turn and
vehicle-level sample (|W (m - o)| = F and W (m - o) . g_hat = F sin(dip)); optionally the horizontal soft iron."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.errors import FitRefused, InputError
from ..geometry.solvers import gauss_newton, numeric_jacobian
from ..estimators.gravity import Prepared, accel_direction_noise, gyro_level_frame, turn_gravity
from .common import MethodResult, bench_lines, fmt_vector, horizontal_from_dip, level_tilt_text, theta_steps
from .steps import Bench, full_covariance, level_step, require_turn, soft_iron_check, turn_coverage
from .whitening import fit_offset_with_gravity, whitened_residual, whitening


# ================================================================================================== tilt-aware
def _soft_matrix(e: np.ndarray) -> np.ndarray:
    return np.array([[1.0 + e[0], e[2], 0.0], [e[2], 1.0 + e[1], 0.0], [0.0, 0.0, 1.0]])


def fit_horizontal_soft_iron(mag: np.ndarray, down: np.ndarray, W_b: np.ndarray, F: float, dip_deg: float,
                             sigma_raw: float, sigma_g: float, o0: np.ndarray, passes: int = 3):
    """Offset and a horizontal soft-iron correction S (symmetric, x/y block) with W = S W_bench, from the turn.

    A turn sees the horizontal field at every heading, so the 2x2 horizontal block of the vehicle's soft iron is
    observable (its scale too: |b| = F and b.g = F sin(dip) fix H); its coupling with z is not. Parameters
    p = (o, e_xx, e_yy, e_xy); numerical Jacobian, weights fixed per pass. Returns (o, S, cov_p 6x6, chi2)."""
    sin_dip = math.sin(math.radians(dip_deg))
    has = np.isfinite(down).all(axis=1)
    g = np.where(has[:, None], down, 0.0)
    p = np.concatenate([o0, np.zeros(3)])
    Hinv, chi2 = np.eye(6), float("nan")

    def raw_res(q):
        Wq = _soft_matrix(q[3:]) @ W_b
        cc = (mag - q[:3]) @ Wq.T
        return np.linalg.norm(cc, axis=1) - F, np.sum(cc * g, 1) - F * sin_dip

    for _ in range(passes):
        Wp = _soft_matrix(p[3:]) @ W_b
        wts = whitening((mag - p[:3]) @ Wp.T, down, Wp, sigma_raw, sigma_g)

        residual = whitened_residual(raw_res, wts, has, lambda q: [1e-6 * F] * 3 + [1e-7] * 3)
        p, Hinv, chi2, _, _ = gauss_newton(residual, p, max_iter=30)
    return p[:3], _soft_matrix(p[3:]), Hinv * max(chi2, 1.0), chi2


@dataclass
class _Fit:
    """The tilt-aware fit as it stands: offset, matrix and their covariances, and what it says about itself."""

    o: np.ndarray
    W: np.ndarray
    cov_o: np.ndarray
    cov12: np.ndarray
    chi2: float
    #: the bench-parameter sensitivity of the offset (3 x 13), for the bench's share of the covariance
    J: np.ndarray
    si: dict
    warn: str | None
    assumptions: list[str]
    soft_line: str | None = None


def _check_inputs(bench: Bench, turn: Prepared | None, vehicle_soft_iron: str) -> tuple[Prepared, float]:
    if vehicle_soft_iron not in ("auto", "on", "off"):
        raise InputError(f"vehicle_soft_iron must be auto, on or off, got {vehicle_soft_iron!r}")
    if turn is None:
        raise InputError("method tilt-aware: step 3 (--turn) is missing; it needs the turn on the ground (with "
                         "accelerometer) and optionally the vehicle-level pose")
    if bench.dip_deg is None:
        raise FitRefused("method tilt-aware: step 1 (--bench) has no accelerometer data, so the dip angle is unknown; "
                         "record the bench rotation with the accelerometer or use --method paper")
    if not turn.has_gravity:
        raise FitRefused("method tilt-aware: step 3 (--turn) has no quasi-static accelerometer samples; record the "
                         "turn with the accelerometer (slowly) or use --method paper")
    return turn, bench.dip_deg


def _hard_iron_fit(bench: Bench, dip_deg: float, mag: np.ndarray, down: np.ndarray,
                   sigma_g: float) -> tuple[_Fit, dict]:
    """The offset with the bench's W and dip, its covariance from the noise and from the bench's parameters."""
    W, F = bench.matrix, bench.field_strength
    o0 = None

    def estimate(theta: np.ndarray) -> np.ndarray:
        Wt = theta[3:12].reshape(3, 3)
        o, *_ = fit_offset_with_gravity(mag, down, Wt, F, float(theta[12]), bench.noise_std_raw, sigma_g, o0=o0,
                                        passes=2)
        return o

    o, cov_noise, chi2, info = fit_offset_with_gravity(mag, down, W, F, dip_deg, bench.noise_std_raw, sigma_g)
    o0 = o
    theta = bench.theta()
    J = numeric_jacobian(estimate, theta, theta_steps(bench))
    cov_o = cov_noise + J @ bench.theta_covariance() @ J.T
    si, warn = soft_iron_check(mag, o, W, F, bench.noise_std_raw, horizontal=horizontal_from_dip(bench))
    fit = _Fit(o=o, W=W, cov_o=cov_o, cov12=full_covariance(cov_o, J, bench), chi2=chi2, J=J, si=si, warn=warn,
               assumptions=["the vehicle adds a hard-iron offset only (no soft iron): W and the dip are those of the "
                            "bench"])
    return fit, info


def _with_horizontal_soft_iron(fit: _Fit, bench: Bench, dip_deg: float, mag: np.ndarray, down: np.ndarray,
                               sigma_g: float, always: bool) -> _Fit | None:
    """The fit with a horizontal soft-iron correction S (W = S W_bench), or None when it does not lower the
    field-strength scatter (and is not asked for ``always``)."""
    W, F = fit.W, bench.field_strength
    o2, S, cov_p, chi2_s = fit_horizontal_soft_iron(mag, down, W, F, dip_deg, bench.noise_std_raw,
                                                    sigma_g, fit.o)
    W2 = S @ W
    si2, warn2 = soft_iron_check(mag, o2, W2, F, bench.noise_std_raw, horizontal=horizontal_from_dip(bench))
    if not (always or si2["scatter_ratio"] < fit.si["scatter_ratio"]):
        return None
    # covariance: the fit's own (o, e) plus the bench's W propagated through the hard-iron-only sensitivity
    Jw = numeric_jacobian(lambda q: np.concatenate([q[:3], (_soft_matrix(q[3:]) @ W).ravel()]),
                          np.concatenate([o2, [S[0, 0] - 1, S[1, 1] - 1, S[0, 1]]]),
                          np.full(6, 1e-6))
    cov12_s = Jw @ cov_p @ Jw.T
    if bench.covariance is not None:
        Sk = np.kron(S, np.eye(3))  # vec(S W) = (S x I) vec(W), row-major
        cov12_s[3:, 3:] += Sk @ bench.covariance[3:, 3:] @ Sk.T
    cov12_s[:3, :3] += fit.J @ bench.theta_covariance() @ fit.J.T
    si = fit.si
    soft_line = (f"vehicle soft iron: the field strength scattered {si['scatter_ratio']:.1f}x the bench noise; "
                 f"a horizontal correction S = [[{S[0, 0]:.4f}, {S[0, 1]:.4f}], [{S[1, 0]:.4f}, {S[1, 1]:.4f}]] "
                 f"(W = S W_bench) brings it to {si2['scatter_ratio']:.1f}x")
    return _Fit(o=o2, W=W2, cov_o=cov12_s[:3, :3], cov12=cov12_s, chi2=chi2_s, J=fit.J,
                si={**si2, "scatter_ratio_before": si["scatter_ratio"], "soft_iron_matrix": S}, warn=warn2,
                assumptions=["the vehicle's soft iron is horizontal (x/y block): its coupling with z cannot be seen "
                             "in a turn on the ground; the dip is the bench's"], soft_line=soft_line)


def _bench_level_line(bench: Bench, dip_deg: float, bench_level: Prepared, lv, W: np.ndarray) -> str | None:
    """The vertical field on the bench-level pose with the sensor offset and ``W`` (a check only)."""
    cb = (bench_level.mag - bench.offset) @ W.T
    rows_b = bench_level.gravity_rows()
    if not rows_b.any():
        return None
    dz = float(np.mean(np.sum(cb[rows_b] * bench_level.down_rows[rows_b], 1)) - bench.field_strength * math.sin(
        math.radians(dip_deg)))
    return (f"step 2 bench level (check only): the bench calibration reads the vertical field "
            f"{dz:+.2f} {bench.units} off F sin(dip) at tilt {level_tilt_text(lv)}")


def tilt_aware(bench: Bench, turn: Prepared | None, vehicle_level: Prepared | None,
               bench_level: Prepared | None = None, *, vehicle_soft_iron: str = "auto") -> MethodResult:
    """``vehicle_soft_iron``: "auto" (fit a horizontal soft-iron correction from the turn when the field-strength
    scatter shows one), "on" (always) or "off" (hard iron only, like the paper)."""
    turn, dip_deg = _check_inputs(bench, turn, vehicle_soft_iron)
    cov_turn = turn_coverage(turn, bench.matrix)
    require_turn(cov_turn)
    levels = []
    parts = [turn]
    if vehicle_level is not None:
        levels.append(level_step(vehicle_level, bench.matrix))
        parts.append(vehicle_level)
    if bench_level is not None:
        levels.append(level_step(bench_level, bench.matrix))
    # the turn's gravity: per sample when reliable, else one level frame: the gyro's rotation axis while turning
    # where there is one (quasi-static samples include a car braking in a straight line), else the mean of the
    # quasi-static samples
    grav = gyro_level_frame(turn, turn_gravity(turn))
    mag = np.vstack([p.mag for p in parts])
    down = np.vstack([grav.down] + [p.down if p.down is not None else np.full_like(p.mag, np.nan)
                                    for p in parts[1:]])
    sigma_g = grav.sigma_rad if grav.mode == "mean level frame" else accel_direction_noise(turn)
    F = bench.field_strength

    fit, info = _hard_iron_fit(bench, dip_deg, mag, down, sigma_g)
    warnings = list(cov_turn.notes)
    if grav.mode == "mean level frame":
        warnings.append(f"tilt-aware: {grav.describe()}")
    if vehicle_soft_iron == "on" or (vehicle_soft_iron == "auto" and fit.warn):
        soft = _with_horizontal_soft_iron(fit, bench, dip_deg, mag, down, sigma_g, always=vehicle_soft_iron == "on")
        if soft is not None:
            fit = soft
            warnings.append("tilt-aware: the vehicle distorts the field (soft iron); its horizontal part was fitted "
                            "from the turn, its coupling with the vertical cannot be seen without tipping the "
                            "vehicle: check against a full rotation (--reference) if ever possible")
    if fit.warn:
        warnings.append(fit.warn)
    o, W, chi2 = fit.o, fit.W, fit.chi2
    # the dip seen over the vehicle recordings with the fitted offset (a check of the bench dip and of alignment)
    c = (mag - o) @ W.T
    rows = np.isfinite(down).all(axis=1)
    dips = np.degrees(np.arcsin(np.clip(np.sum(c[rows] * down[rows], 1) / np.linalg.norm(c[rows], axis=1), -1, 1)))
    vh = o - bench.offset
    std = np.sqrt(np.diag(fit.cov_o))
    steps = bench_lines(bench) + [
        f"step 3 turn: {cov_turn.span_deg:.0f} deg of heading (from the {cov_turn.source}), tilt up to "
        f"{cov_turn.tilt_max_deg:.1f} deg{' (apparent: accelerations)' if grav.mode == 'mean level frame' else ''}, "
        f"{len(turn.mag)} samples ({int(turn.gravity_rows().sum())} quasi-static); {grav.describe()}",
    ]
    if bench_level is not None:
        line = _bench_level_line(bench, dip_deg, bench_level, levels[-1], W)
        if line:
            steps.insert(1, line)
    if vehicle_level is not None:
        steps.append(f"step 4 vehicle level: {len(vehicle_level.mag)} samples, tilt {level_tilt_text(levels[0])} (used as "
                     "samples, not as one mean Z)")
    if fit.soft_line:
        steps.append(fit.soft_line)
    steps.append(f"tilt-aware fit: {info['n_field']} field + {info['n_gravity']} gravity residuals, chi2/dof "
                 f"{chi2:.2f}; total offset {fmt_vector(o, std)} = sensor {fmt_vector(bench.offset)} + vehicle hard iron "
                 f"{fmt_vector(vh)}")
    q = {"turn_span_deg": cov_turn.span_deg, "turn_span_source": cov_turn.source, "chi2_per_dof": chi2,
         "turn_tilt_max_deg": cov_turn.tilt_max_deg, "vehicle_dip_deg": float(np.mean(dips)),
         "vehicle_dip_std_deg": float(np.std(dips)), "accel_direction_noise_rad": sigma_g,
         "gravity_mode": grav.mode}
    q.update(info)
    q.update(fit.si)
    return MethodResult(method="tilt-aware", offset=o, matrix=W.copy(), field_strength=F, units=bench.units,
                        frame=bench.frame, offset_cov=fit.cov_o, covariance=fit.cov12, dip_deg=bench.dip_deg,
                        sensor_offset=bench.offset.copy(), steps=steps, warnings=warnings,
                        assumptions=fit.assumptions, quality=q)
