"""Known heading: one pose at a known (true) heading, offset = m - W^-1 R^T b_WMM (ArduPilot's large-vehicle
``mag_cal_fixed_yaw``, which writes ``offsets = field - measurement`` with its additive sign)."""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import InputError
from ..geometry.attitude import pitch_roll_from_accel
from ..geometry.rotations import R_body_to_ned_from_euler
from ..geometry.solvers import gauss_newton, numeric_jacobian
from ..estimators.gravity import Prepared
from ..core.units import unit_to_ut
from .common import FIELD_ERROR_F_NT, MethodResult, Site, bench_lines, fmt_vector, level_tilt_text, site_field
from .prediction import MEASURE, term
from .steps import SOFT_IRON_SCATTER_RATIO, Bench, full_covariance, level_step, soft_iron_check

#: tilt uncertainty of the accelerometer's attitude for known-heading (deg): accelerometer calibration and mounting
TILT_STD_DEG = 0.2


#: the first parameters of the known-heading estimate, whose uncertainties are given (the bench's follow)
_SOURCES = ("heading", "declination", "inclination", "field_strength", "pitch", "roll")


def _check_inputs(pose: Prepared | None, heading_deg: float | None, heading_std_deg: float,
                  gain: float | None) -> tuple[Prepared, float]:
    if pose is None:
        raise InputError("method known-heading: needs the vehicle standing at a known heading: step 4 "
                         "(--vehicle-level) is missing")
    if heading_deg is None:
        raise InputError("method known-heading: --heading (the vehicle's true heading in the vehicle-level pose, deg "
                         "clockwise from true north) is missing")
    if gain is not None and not (math.isfinite(gain) and gain > 0):
        raise InputError(f"--gain must be a positive finite number (raw units per uT), got {gain:g}")
    if not (math.isfinite(heading_std_deg) and heading_std_deg > 0):
        raise InputError(f"--heading-std must be a positive finite number of degrees, got {heading_std_deg:g}")
    return pose, heading_deg


def _scale(bench: Bench | None, units: str, F_uT: float, gain: float | None,
           warnings: list[str]) -> tuple[np.ndarray, float, str, str]:
    """(W, field strength in the recording's units, frame, how they were chosen): the bench's, else identity at
    the unit's own scale or at ``gain`` counts per uT."""
    to_ut = unit_to_ut(units)
    if bench is not None:
        if bench.frame != "accelerometer":
            warnings.append("known-heading: the bench W is magnetometer-only (no accelerometer): its rotation against "
                            "the vehicle's axes is unknown and goes straight into the offset")
        return bench.matrix, bench.field_strength, bench.frame, \
            "W and field strength from the bench, field direction from the WMM"
    if to_ut is not None:
        return np.eye(3), F_uT / to_ut, "sensor", f"W = identity (the sensor's own {units} scale), field from the WMM"
    if gain is not None:
        return np.eye(3), gain * F_uT, "sensor", f"W = identity at --gain {gain:g} counts/uT, field from the WMM"
    raise InputError("method known-heading: the recording is in raw counts; give --bench (for the scale factors) "
                     "or --gain (counts per uT)")


def _pose_tilt(pose: Prepared, warnings: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pose's readings with their pitch and roll (deg) from the accelerometer, or level without one."""
    if pose.has_gravity:
        rows = pose.gravity_rows()
        pitch, roll = pitch_roll_from_accel(-pose.down_rows[rows])
        return pose.mag[rows], pitch, roll
    warnings.append("known-heading: no accelerometer: the pose is assumed exactly level")
    return pose.mag, np.zeros(len(pose.mag)), np.zeros(len(pose.mag))


def _offset_covariance(estimate, x0: np.ndarray, sd: np.ndarray, mag: np.ndarray,
                       bench: Bench | None) -> tuple[np.ndarray, np.ndarray]:
    """The offset's covariance (noise of the pose's mean, plus every parameter's uncertainty propagated through
    ``estimate``) and the Jacobian of the offset by parameter."""
    cov_x = np.zeros((19, 19))
    cov_x[:6, :6] = np.diag(sd ** 2)
    if bench is not None:
        cov_x[6:, 6:] = bench.theta_covariance()
    steps_x = np.sqrt(np.diag(cov_x))
    steps_x = np.where(steps_x > 0, steps_x, 0.0)
    J = numeric_jacobian(estimate, x0, steps_x)
    resid = mag - np.mean(mag, axis=0)
    cov_noise = np.cov(resid.T) / max(len(mag), 1) if len(mag) > 1 else np.zeros((3, 3))
    return cov_noise + J @ cov_x @ J.T, J


def _terms(J: np.ndarray, sd: np.ndarray, field_: dict, with_bench: bool) -> dict:
    """The given inputs' share of the offset (``MethodResult.terms``). The given heading is the measurement this
    method calibrates from, with its stated 1-sigma (--heading-std): measured, in the predicted (judged) part like
    the pose's noise and the bench; assumed -- what the recordings cannot check -- the field model's declination,
    inclination and intensity and the accelerometer's tilt error."""
    text = {"heading": f"the true heading given (+-{sd[0]:.2f} deg, --heading-std)",
            "declination": f"the field model's declination at the site (+-{sd[1]:.2f} deg 1-sigma)",
            "inclination": f"the field model's inclination at the site (+-{sd[2]:.2f} deg 1-sigma)",
            "field_strength": f"the field model's total intensity (+-{100 * sd[3]:.2f} %)",
            "pitch": f"the accelerometer's pitch error ({sd[4]:g} deg assumed: calibration and mounting)",
            "roll": f"the accelerometer's roll error ({sd[5]:g} deg assumed: calibration and mounting)"}
    units = {"field_strength": "relative"}
    out = {}
    for k, name in enumerate(_SOURCES):
        if name == "field_strength" and with_bench:
            continue   # the bench's field strength is measured (its covariance)
        how = MEASURE["tilt" if name in ("pitch", "roll") else name]
        kind = "measured" if name == "heading" else "assumed"
        out[name] = term(J[:, k] * sd[k], kind, float(sd[k]), units.get(name, "deg"), text[name], how)
    return out


def _noise_raw(pose: Prepared, bench: Bench | None) -> tuple[float, str]:
    """Per-axis raw noise: the bench's, else the standing pose's own scatter (the vehicle does not move)."""
    if bench is not None:
        return bench.noise_std_raw, "the bench noise"
    resid = pose.mag - np.mean(pose.mag, axis=0)
    return float(np.sqrt(np.mean(np.var(resid, axis=0)))), "the pose's noise"


def turn_soft_iron(turn: Prepared | None, pose: Prepared, o: np.ndarray, W: np.ndarray, F: float,
                   bench: Bench | None, H: float, warnings: list[str]) -> dict | None:
    """What a turn shows that known-heading's model (W fixed, one offset) cannot represent: the vehicle's horizontal
    soft iron, measured (``_soft_iron_harmonic``) to be counted in the prediction (``soft_iron_term``).

    The turn's field strength is taken with the best offset for this W (so that the offset the given heading put
    wrong, a first-harmonic scatter, does not count): what still scatters beyond the noise is the vehicle's soft
    iron -- tilt-aware's check (``steps.soft_iron_check``, the same threshold, a warning naming the method that
    fits it) -- which a single pose cannot see and which moves every other heading (referee refd: 5 % soft iron
    accepted at 0.5 deg predicted, 5.6 deg worst). None without a turn (nothing to check it against)."""
    if turn is None:
        return None
    sigma_raw, noise_name = _noise_raw(pose, bench)
    mag = turn.mag[np.isfinite(turn.mag).all(axis=1)]

    def residual(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = (mag - p) @ W.T
        rho = np.linalg.norm(c, axis=1)
        return rho - F, -((c / rho[:, None]) @ W)

    o_turn = gauss_newton(residual, np.asarray(o, dtype=float), max_iter=30)[0]
    si, warn = soft_iron_check(mag, o_turn, W, F, sigma_raw, horizontal=H)
    e, e_se = _soft_iron_harmonic((mag - o_turn) @ W.T, F)
    if warn:
        fix = ("--method tilt-aware fits it from the turn" if bench is not None else
               "the bench rotation (--bench, with the accelerometer) and --method tilt-aware fit it from the turn")
        warnings.append(f"known-heading: the turn (step 3) shows soft iron, which one pose at a known heading cannot "
                        f"correct: with the best offset for its W the field strength scatters "
                        f"{si['scatter_ratio']:.1f}x {noise_name} (tilt-aware's {SOFT_IRON_SCATTER_RATIO:g}x), a "
                        f"horizontal soft iron of {100 * math.hypot(*e):.1f} % swinging the heading by "
                        f"+-{math.degrees(math.hypot(*e)):.1f} deg: counted in the prediction; {fix}, or calibrate "
                        "against a full rotation of the mounted compass (--reference)")
    return {**si, "noise_source": noise_name, "turn_offset": o_turn, "soft_iron_xx_yy_xy": e,
            "soft_iron_std": e_se, "soft_iron_size": math.hypot(*e)}


def _soft_iron_harmonic(c: np.ndarray, F: float) -> tuple[np.ndarray, np.ndarray]:
    """The horizontal soft iron E = [[a, b], [b, -a]] (sensor x/y) the turn's calibrated readings ``c`` show, and
    its standard error: (I + E) stretches the horizontal field H by H (a cos 2psi + b sin 2psi), so |c| by
    (H^2 / F) times that (first harmonic: the offset's error, fitted alongside). Its size e = |(a, b)| is the
    heading error it makes (rad, amplitude), measured: the field-strength scatter sees it only beyond the noise."""
    psi = np.arctan2(c[:, 1], c[:, 0])
    X = np.column_stack([np.ones(len(c)), np.cos(psi), np.sin(psi), np.cos(2 * psi), np.sin(2 * psi)])
    rho = np.linalg.norm(c, axis=1)
    coef, *_ = np.linalg.lstsq(X, rho, rcond=None)
    dof = max(len(rho) - X.shape[1], 1)
    s2 = float(np.sum((rho - X @ coef) ** 2)) / dof
    cov = s2 * np.linalg.inv(X.T @ X)
    to_e = F / float(np.median(np.linalg.norm(c[:, :2], axis=1))) ** 2
    return coef[3:] * to_e, np.sqrt(np.diag(cov)[3:]) * to_e


def soft_iron_term(check: dict | None, pose_c: np.ndarray, W: np.ndarray) -> dict:
    """The unmodelled soft iron's share (``MethodResult.terms``, measured): the change (offset, W) between this
    calibration and the one with the turn's E (the offset at the pose absorbs E's error there, W - (I - E) W = E W),
    each component of E widened by its standard error so that one hidden in the noise still counts."""
    if check is None:
        return {}
    e, se = check["soft_iron_xx_yy_xy"], check["soft_iron_std"]
    a, b = (np.sign(v) * math.hypot(v, s) for v, s in zip(e, se))
    E = np.array([[a, b, 0.0], [b, -a, 0.0], [0.0, 0.0, 0.0]])
    delta = np.concatenate([np.linalg.solve(W, E @ pose_c), (E @ W).ravel()])
    size = math.hypot(a, b)
    return {"soft_iron": term(delta, "measured", size, "relative",
                              f"the vehicle's horizontal soft iron the turn shows ({100 * size:.2f} %, its "
                              f"{math.degrees(size):.2f} deg heading swing that one pose cannot correct)",
                              None)}


# ================================================================================================== known heading
def known_heading(pose: Prepared | None, site: Site | None, heading_deg: float | None, *,
                  heading_std_deg: float = 0.5, bench: Bench | None = None, gain: float | None = None,
                  turn: Prepared | None = None) -> MethodResult:
    """Offset from one pose at a known true heading: ``o = mean(m_i - W^-1 R_i^T b_ned)``.

    ``R_i = Rz(heading) Ry(pitch_i) Rx(roll_i)`` with pitch and roll from the accelerometer; ``b_ned`` the WMM field
    (true-north frame, so ``heading`` is a true heading: GNSS dual-antenna heading or a surveyed line). ArduPilot's
    ``Compass::mag_cal_fixed_yaw`` (AP_Compass_Calibration.cpp) computes ``offsets = field - measurement`` from the
    WMM field rotated by the AHRS roll/pitch and the given yaw, with its additive sign (corrected = raw + offsets)
    and resets the diagonal/off-diagonal scale to identity; compasscal's offset is subtracted, so it is
    ``measurement - field``. W comes from the bench when there is one, else identity (the sensor's own scale).
    A ``turn`` given with it is checked for the soft iron this model cannot represent (``turn_soft_iron``).
    """
    pose, heading_deg = _check_inputs(pose, heading_deg, heading_std_deg, gain)
    units = pose.recording.units
    field_, F_uT = site_field("known-heading", site)
    assert site is not None  # site_field refuses a missing site
    warnings: list[str] = []
    W, F, frame, scale_how = _scale(bench, units, F_uT, gain, warnings)
    level = level_step(pose, W)
    mag, pitch, roll = _pose_tilt(pose, warnings)

    def estimate(x: np.ndarray) -> np.ndarray:
        # x = (heading, declination, inclination, F scale, pitch bias, roll bias, o_s(3), W(9), dip)
        psi, dec, inc, fs, dp, dr = x[:6]
        Wt = x[9:18].reshape(3, 3) if bench is not None else W
        b_ned = F * fs * np.array([math.cos(math.radians(inc)) * math.cos(math.radians(dec)),
                                   math.cos(math.radians(inc)) * math.sin(math.radians(dec)),
                                   math.sin(math.radians(inc))])
        R = R_body_to_ned_from_euler(np.radians(psi), np.radians(pitch + dp), np.radians(roll + dr))
        b_body = np.einsum("nji,j->ni", R, b_ned)
        return np.mean(mag - np.linalg.solve(Wt, b_body.T).T, axis=0)

    dec = field_["declination_deg"]
    inc = field_["inclination_deg"]
    theta = bench.theta() if bench is not None else np.zeros(13)
    x0 = np.concatenate([[heading_deg, dec, inc, 1.0, 0.0, 0.0], theta])
    o = estimate(x0)
    f_rel = 0.0 if bench is not None else FIELD_ERROR_F_NT / field_["total_nT"]
    sd = np.array([heading_std_deg, field_["declination_std_deg"], field_["inclination_std_deg"], f_rel,
                   TILT_STD_DEG, TILT_STD_DEG])
    cov_o, J = _offset_covariance(estimate, x0, sd, mag, bench)
    by_source = {name: np.abs(J[:, k] * sd[k]) for k, name in enumerate(_SOURCES)}
    cov12 = full_covariance(cov_o, J[:, 6:] if bench is not None else None, bench)
    H = F * math.cos(math.radians(inc))
    turn_check = turn_soft_iron(turn, pose, o, W, F, bench, H, warnings)
    std = np.sqrt(np.diag(cov_o))
    warnings.append("known-heading: a single pose gives the hard-iron offset only; it cannot see soft iron or scale "
                    f"errors ({'taken from the bench' if bench is not None else 'assumed absent, as ArduPilot does'}), "
                    f"and every degree of heading error moves the offset by {H * math.radians(1):.2g} {units}")
    steps = (bench_lines(bench) if bench is not None else []) + [
        f"field model {field_['model']} at {site.lat_deg:.4f}, {site.lon_deg:.4f}, {site.date}: D {dec:.2f} +- "
        f"{field_['declination_std_deg']:.2f} deg, I {inc:.2f} +- {field_['inclination_std_deg']:.2f} deg",
        f"step 4 pose at known true heading {heading_deg:.2f} +- {heading_std_deg:.2f} deg: {len(mag)} samples, "
        f"tilt {level_tilt_text(level)}; {scale_how}",
        f"known-heading: offset {fmt_vector(o, std)}; from the heading {fmt_vector(by_source['heading'])}, the declination "
        f"{fmt_vector(by_source['declination'])}",
    ]
    if turn_check is not None:
        steps.append(f"soft-iron check on the turn (step 3): with the best offset for W the field strength scatters "
                     f"{turn_check['scatter_ratio']:.2f}x {turn_check['noise_source']} (soft iron beyond "
                     f"{SOFT_IRON_SCATTER_RATIO:g}x); its horizontal soft iron "
                     f"{100 * turn_check['soft_iron_size']:.2f} % (counted in the prediction)")
    else:
        warnings.append("known-heading: no turn (step 3) to check the vehicle's soft iron against: give --turn and "
                        "the field strength over it shows soft iron this method would miss")
    terms = {**_terms(J, sd, field_, bench is not None),
             **soft_iron_term(turn_check, np.mean((mag - o) @ W.T, axis=0), W)}
    if "soft_iron" in terms:
        # the covariance holds every term (``vehicle_prediction`` takes the assumed ones back out)
        d = terms["soft_iron"]["delta"]
        cov12 = cov12 + np.outer(d, d)
        cov_o = cov_o + np.outer(d[:3], d[:3])
    q = {"wmm": field_, "heading_deg": heading_deg, "heading_std_deg": heading_std_deg,
         "pose_tilt_deg": level.tilt_mean_deg, "offset_std_by_source": by_source, "n_samples": int(len(mag)),
         "turn_soft_iron": turn_check}
    return MethodResult(method="known-heading", offset=o, matrix=np.array(W, dtype=float), field_strength=F,
                        units=units, frame=frame, offset_cov=cov_o, covariance=cov12, dip_deg=inc,
                        sensor_offset=None if bench is None else bench.offset.copy(), steps=steps, warnings=warnings,
                        assumptions=["the heading is true (GNSS or surveyed), the field is the WMM's, W is "
                                     + ("the bench's" if bench is not None else "identity")], quality=q,
                        terms=terms)
