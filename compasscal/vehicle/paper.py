"""The paper's sec. 4.2 procedure (Dai et al. 2012): bench scale factors, Hz1 (bench, level), X/Y hard iron from a
turn on the ground, Hz2 (vehicle, level); Z hard iron = Hz2 - Hz1 (additive offsets: the sign erratum), with the
full bench model and Hz read as ``(W m)_z`` (heading-independent)."""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import InputError
from ..geometry.solvers import circle_fit, numeric_jacobian
from ..estimators.gravity import Prepared
from .turn_checks import check_turn_scale
from .common import MethodResult, bench_lines, horizontal_from_dip, level_tilt_text, theta_steps
from .steps import (LEVEL_WARN_TILT_DEG, STEP_NAMES, Bench, full_covariance, level_step, require_turn, soft_iron_check,
                    turn_coverage)


# ================================================================================================== paper
def paper(bench: Bench, bench_level: Prepared | None, turn: Prepared | None,
          vehicle_level: Prepared | None, site_inclination_deg: float | None = None) -> MethodResult:
    """The paper's four steps with the full bench model; Hz read as ``(W m)_z`` (heading-independent).
    ``site_inclination_deg``: the field model's at the site, for the turn's scale check where the bench measured
    no dip (``turn_checks.check_turn_scale``)."""
    for name, prep in (("bench_level", bench_level), ("turn", turn), ("vehicle_level", vehicle_level)):
        if prep is None:
            raise InputError(f"method paper: {STEP_NAMES[name]} is missing; the paper's procedure needs all "
                             "four recordings (or use --method tilt-aware / turn-only / known-heading)")
    assert bench_level is not None and turn is not None and vehicle_level is not None  # checked just above
    W = bench.matrix
    l1 = level_step(bench_level, W)
    l2 = level_step(vehicle_level, W)
    cov_turn = turn_coverage(turn, W)
    require_turn(cov_turn)

    def estimate(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float, float]:
        o_s, Wt = theta[:3], theta[3:12].reshape(3, 3)
        centre, radius, ccov = circle_fit(turn.mag @ Wt[:2].T)
        hz1 = float(np.mean(bench_level.mag @ Wt[2]))
        hz2 = float(np.mean(vehicle_level.mag @ Wt[2]))
        v = np.array([centre[0], centre[1], float(Wt[2] @ o_s) + hz2 - hz1])
        return np.linalg.solve(Wt, v), ccov, radius, hz1, hz2

    theta = bench.theta()
    o_total, ccov, radius, hz1, hz2 = estimate(theta)
    H = horizontal_from_dip(bench)
    # noise: circle centre, the two level means; systematic: a tilt t of a "level" pose moves (W m)_z by up to
    # H sin(t) (the horizontal field leaks into z), so each level reading carries that much of unknown bias
    var_v = np.zeros((3, 3))
    var_v[:2, :2] = ccov[:2, :2]
    var_v[2, 2] = l1.z_corrected_std ** 2 + l2.z_corrected_std ** 2
    sys_z = 0.0
    for lv in (l1, l2):
        if lv.tilt_mean_deg is not None:
            sys_z += (H * math.sin(math.radians(lv.tilt_mean_deg))) ** 2
    var_v[2, 2] += sys_z
    Winv = np.linalg.inv(W)
    cov_noise = Winv @ var_v @ Winv.T
    J = numeric_jacobian(lambda t: estimate(t)[0], theta, theta_steps(bench))
    cov_o = cov_noise + J @ bench.theta_covariance() @ J.T
    cov12 = full_covariance(cov_o, J, bench)

    warnings: list[str] = []
    dip, dip_source = ((bench.dip_deg, "the bench's accelerometer") if bench.dip_deg is not None
                       else (site_inclination_deg, "the field model at the site"))
    scale, scale_note = check_turn_scale("paper", radius, bench, dip, dip_source, cov_turn.tilt_max_deg)
    warnings += [scale_note] if scale_note else []
    for lv in (l1, l2):
        if lv.tilt_mean_deg is not None and lv.tilt_mean_deg > LEVEL_WARN_TILT_DEG:
            warnings.append(f"{STEP_NAMES[lv.name]}: tilted {lv.tilt_mean_deg:.1f} deg; the paper's method "
                            f"assumes level, which biases Hz by up to {H * math.sin(math.radians(lv.tilt_mean_deg)):.1f} "
                            f"{bench.units} (use --method tilt-aware)")
        elif lv.tilt_mean_deg is None:
            warnings.append(f"{STEP_NAMES[lv.name]}: no accelerometer, level is taken on trust")
    if cov_turn.tilt_max_deg is not None and cov_turn.tilt_max_deg > 5.0:
        warnings.append(f"step 3 (--turn): the vehicle tilted up to {cov_turn.tilt_max_deg:.1f} deg during the turn; "
                        "the paper's horizontal circle ignores it (use --method tilt-aware)")
    warnings += cov_turn.notes
    si, warn = soft_iron_check(np.vstack([turn.mag, vehicle_level.mag]), o_total, W, bench.field_strength,
                                    bench.noise_std_raw, horizontal=H)
    if warn:
        warnings.append(warn)
    wzz = W[2, 2]
    hz1_raw, hz2_raw = hz1 / wzz, hz2 / wzz
    vh = o_total - bench.offset
    steps = bench_lines(bench) + [
        f"step 2 bench level: Hz1 = {hz1_raw:.2f} {bench.units} (heading-independent (W m)_z / W_zz; raw mean mz "
        f"{l1.z_raw:.2f}), tilt {level_tilt_text(l1)}, {l1.n} samples",
        f"step 3 turn: {cov_turn.span_deg:.0f} deg of heading (from the {cov_turn.source}), circle radius "
        f"{radius:.1f}, X/Y total offset {o_total[0]:.2f}, {o_total[1]:.2f} -> vehicle hard iron X {vh[0]:+.2f}, "
        f"Y {vh[1]:+.2f}",
        f"step 4 vehicle level: Hz2 = {hz2_raw:.2f} {bench.units}, tilt {level_tilt_text(l2)}; vehicle Z hard iron "
        f"Hz2 - Hz1 = {hz2_raw:.2f} - {hz1_raw:.2f} = {hz2_raw - hz1_raw:+.2f} (additive offsets: the Z reading's "
        f"difference as measured, not the paper's printed sign); total Z offset = sensor {bench.offset[2]:+.2f} + vehicle {vh[2]:+.2f} = {o_total[2]:+.2f}",
    ]
    q = {"hz1": hz1_raw, "hz2": hz2_raw, "hz1_raw_mean": l1.z_raw, "hz2_raw_mean": l2.z_raw,
         "turn_span_deg": cov_turn.span_deg, "turn_span_source": cov_turn.source, "circle_radius": radius,
         "bench_level_tilt_deg": l1.tilt_mean_deg, "vehicle_level_tilt_deg": l2.tilt_mean_deg,
         "level_tilt_systematic": math.sqrt(sys_z), "turn_scale": scale}
    q.update(si)
    return MethodResult(method="paper", offset=o_total, matrix=W.copy(), field_strength=bench.field_strength,
                        units=bench.units, frame=bench.frame, offset_cov=cov_o, covariance=cov12,
                        dip_deg=bench.dip_deg, sensor_offset=bench.offset.copy(), steps=steps, warnings=warnings,
                        assumptions=["the bench-level and vehicle-level poses are level and the turn is horizontal"],
                        quality=q)
