"""The calibration pipeline: clean -> check samples and coverage -> fit -> judge -> Calibration.

Like ArduPilot's CompassCalibrator, every decision has a named threshold, and a refusal says which one failed
and what to do. Estimators only fit; this module decides whether the fit is good enough to hand out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import estimators, quality
from .calibration import Calibration
from .errors import FitRefused, InputError
from .estimators import alignment
from .estimators.base import FitResult
from .geometry.attitude import tilt_deg_about
from .geometry.rotations import polar_rotation_deg
from .limits import EARTH_FIELD_UT
from .preprocess import clean, quasi_static_mask, require_samples
from .recording import Recording
from .units import unit_to_ut

#: usable samples each model needs (NXP AN4246 recommends 40-50 / 100 / 150 for 4 / 7 / 10 parameters)
MIN_SAMPLES = {"minmax": 20, "sphere": 50, "axis": 100, "full": 150, "full-accel": 150}
#: default refusal threshold: worst 1-sigma heading error over yaw, level or at 30 deg tilt, predicted from the fit
MAX_HEADING_ERROR_DEG = 1.0
#: condition number of W beyond which the fit is degenerate (real soft iron stays well below 3:1)
MAX_CONDITION_NUMBER = 10.0
#: a recording whose attitude tilts less than this (with accel) in 90 % of its samples is a yaw-only turn
YAW_ONLY_TILT_DEG = 8.0
YAW_ONLY_TILT_PERCENTILE = 90.0
#: ... or, without accel, whose raw cloud is this flat (smallest / largest principal spread)
YAW_ONLY_FLATNESS = 0.1
#: minimum quasi-static samples for gravity to enter a fit
MIN_STATIC_SAMPLES = 100
#: coverage the magnetometer-only ellipsoid models need (share of the ~100 equal-area cells)
MIN_COVERAGE = {"minmax": 0.0, "sphere": 0.15, "axis": 0.2, "full": 0.25, "full-accel": 0.0}

MODELS = ("auto",) + estimators.MODEL_NAMES
_MORE_DATA = "rotate the sensor through more orientations or use a simpler --model (if there is one)"


@dataclass
class CalibrationRun:
    """Everything a calibration produced: the cleaned input, every fit tried and the chosen Calibration."""

    calibration: Calibration
    recording: Recording
    fit: FitResult
    candidates: dict[str, FitResult] = field(default_factory=dict)
    static_mask: np.ndarray | None = None
    coverage: quality.Coverage | None = None
    notes: list[str] = field(default_factory=list)


def _field_ut(value: float, units: str) -> float | None:
    scale = unit_to_ut(units)
    return None if scale is None else value * scale


#: a fitted magnetometer-to-accelerometer rotation beyond this is an axis-mapping mistake, not mounting error
MAX_PLAUSIBLE_ROTATION_DEG = 20.0


def _check_field_strength(value: float, units: str) -> None:
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"--field-strength must be a positive number in the recording's units, not {value}")
    value_ut = _field_ut(value, units)
    if value_ut is not None and not EARTH_FIELD_UT[0] <= value_ut <= EARTH_FIELD_UT[1]:
        shown = f"{value:g} {units}" if units == "uT" else f"{value:g} {units} is {value_ut:.4g} uT,"
        raise InputError(f"--field-strength {shown} outside Earth's "
                         f"{EARTH_FIELD_UT[0]:g}-{EARTH_FIELD_UT[1]:g} uT: check the value and --units")


def _is_yaw_only(rec: Recording, static: np.ndarray) -> tuple[bool, str]:
    if rec.accel_mps2 is not None and static.sum() >= MIN_STATIC_SAMPLES:
        down = -rec.accel_mps2[static]
        down = down / np.linalg.norm(down, axis=1, keepdims=True)
        # tilt relative to the mean attitude (a turn on a slope is still a turn); a percentile, not the maximum:
        # on a moving vehicle accelerations fake brief tilts
        tilt = float(np.percentile(tilt_deg_about(down, down.mean(axis=0)), YAW_ONLY_TILT_PERCENTILE))
        return tilt < YAW_ONLY_TILT_DEG, f"{YAW_ONLY_TILT_PERCENTILE:g}% of samples tilt less than {tilt:.1f} deg"
    spread = np.linalg.eigvalsh(np.cov(rec.mag.T))
    flat = math.sqrt(max(spread[0], 0.0) / spread[-1]) if spread[-1] > 0 else 0.0
    return flat < YAW_ONLY_FLATNESS, f"the readings lie in a plane (flatness {flat:.3f})"


@dataclass
class Verdict:
    """A candidate fit judged: the reasons to refuse it (empty when it is usable) and its quality figures."""

    problems: list[str]
    quality: dict

    @property
    def usable(self) -> bool:
        return not self.problems


def _judge(fit: FitResult, rec: Recording, max_heading_error_deg: float,
           static: np.ndarray | None = None) -> Verdict:
    """Reasons to refuse this fit (empty when it is usable), and its quality figures.

    The covariance the estimators give assumes independent residuals. Residuals that are correlated in time
    (a field that is not uniform where the sensor moved, slow drifts) carry less information: with lag-1
    autocorrelation rho the variance of a mean grows by (1 + rho) / (1 - rho), and the covariance is inflated by
    that factor so that the predicted heading error stays honest.
    """
    problems, q = quality.judge_matrix(fit.offset, fit.matrix, fit.field_strength, rec.units,
                                       max_condition=MAX_CONDITION_NUMBER, symmetric=fit.frame == "sensor")
    if "determinant" not in q:  # not finite: nothing else to measure
        return Verdict(problems, q)
    problems = [p if p.startswith("implausible field") else f"{p}; {_MORE_DATA}" for p in problems]
    # one pass over the samples for every residual figure (this runs for each candidate model)
    residual = fit.radial_residual(rec.mag)
    q["field_scatter_pct"] = quality.field_scatter_pct(residual + fit.field_strength, fit.field_strength)
    q["noise_std"] = fit.noise_std(residual=residual)
    q["radial_rms"] = float(np.sqrt(np.mean(residual ** 2))) if residual.size else float("nan")
    rho = _lag1_autocorrelation(residual)
    q["residual_lag1_autocorrelation"] = rho
    inflation = max(1.0, (1.0 + rho) / (1.0 - rho))
    q["covariance_inflation"] = inflation
    if fit.covariance is not None and inflation > 1.0:
        fit.covariance = fit.covariance * inflation  # the Calibration hands out this, honest, covariance
    dip = fit.dip_deg
    if dip is None and static is not None and static.sum() >= MIN_STATIC_SAMPLES and rec.accel_mps2 is not None:
        # the heading error depends on the horizontal field: measure the dip rather than assume one
        b = fit.calibrated(rec.mag[static])
        down = -rec.accel_mps2[static]
        with np.errstate(invalid="ignore", divide="ignore"):
            sin_dip = np.einsum("ij,ij->i", b, down) / (np.linalg.norm(b, axis=1) * np.linalg.norm(down, axis=1))
        if np.isfinite(sin_dip).any():
            dip = float(np.degrees(np.arcsin(np.clip(np.nanmedian(sin_dip), -1, 1))))
            q["dip_deg_measured"] = dip
    pred = quality.predicted_heading_error_deg(fit.matrix, fit.covariance, fit.field_strength, dip)
    q["predicted_heading_error_deg"] = pred
    if fit.covariance is not None:
        std = np.sqrt(np.clip(np.diag(fit.covariance), 0, None))
        q["parameter_std"] = {"offset": std[:3], "matrix": std[3:].reshape(3, 3)}
        both = np.array([pred["level"], pred["tilt30"]], dtype=np.float64)
        worst = float(np.max(both)) if np.all(np.isfinite(both)) else float("inf")  # NaN is not "small"
        if worst > max_heading_error_deg:
            problems.append(f"the data determine it too poorly: predicted heading error {worst:.3g} deg > "
                            f"{max_heading_error_deg:g} deg; {_MORE_DATA}, or raise --max-heading-error")
    q["bic"] = _bic(residual, fit.n_params)
    return Verdict(problems, q)


#: autocorrelation is clipped here: beyond it the residual is a drift, and the inflation would be meaningless
MAX_AUTOCORRELATION = 0.95


def _lag1_autocorrelation(residual: np.ndarray) -> float:
    """Lag-1 autocorrelation of the residual in time order (0 for white noise), clipped to MAX_AUTOCORRELATION."""
    r = residual[np.isfinite(residual)]
    if r.size < 3:
        return 0.0
    r = r - r.mean()
    denom = float(np.dot(r, r))
    rho = float(np.dot(r[1:], r[:-1]) / denom) if denom > 0 else 0.0
    return float(min(max(rho, -1.0), MAX_AUTOCORRELATION))


def _bic(residual: np.ndarray, n_params: int) -> float:
    """Bayesian information criterion of the radial residual (Gaussian), for choosing among models."""
    n = residual.size
    rss = float(np.sum(residual * residual))
    if rss <= 0 or n == 0:
        return float("-inf")
    return n * math.log(rss / n) + n_params * math.log(n)


#: samples the held-back rotation check uses at most (evenly spaced in time)
HOLDOUT_MAX_SAMPLES = 200_000
#: the rotation is used only if it lowers the held-back dip-angle std by at least this share
ROTATION_HOLDOUT_GAIN = 0.0


def _rotation_supported(rec: Recording, static: np.ndarray, mag_only_usable: bool) -> tuple[bool, str, dict]:
    """Whether the data support the magnetometer-to-accelerometer rotation: observable and validated on held-back
    samples (real recordings have shown rotations that look better in-sample and worse out of it)."""
    accel = np.where(static[:, None], rec.accel_mps2, np.nan)
    obs = alignment.observability(rec.accel_mps2[static])
    info: dict = {"observability": {k: v for k, v in obs.items() if k in (
        "eigenvalues", "roll_std_deg", "pitch_std_deg", "rotation_observable")}}
    if not mag_only_usable:
        # without gravity the magnetometer alone cannot fit this recording: the joint fit is the only one
        return True, "", info
    if not obs.get("rotation_observable", False):
        return False, (f"the attitudes do not observe it (gravity directions span too little: eigenvalues "
                       f"{', '.join(f'{e:.3f}' for e in obs['eigenvalues'])})"), info
    # the check compares two fits on held-back blocks; beyond HOLDOUT_MAX_SAMPLES evenly spaced ones decide it as well
    stride = max(1, math.ceil(len(rec) / HOLDOUT_MAX_SAMPLES))
    hold = alignment.holdout_dip_std(rec.mag[::stride], accel[::stride])
    info["holdout"] = {k: hold[k] for k in ("dip_std_with_rotation_deg", "dip_std_without_rotation_deg",
                                             "improves", "rotation_deg", "n_train", "n_test")}
    gain = 1 - hold["dip_std_with_rotation_deg"] / hold["dip_std_without_rotation_deg"]
    info["holdout"]["gain"] = gain
    if gain <= ROTATION_HOLDOUT_GAIN:
        return False, (f"on held-back samples it makes the dip-angle std worse "
                       f"({hold['dip_std_with_rotation_deg']:.3f} vs {hold['dip_std_without_rotation_deg']:.3f} deg"
                       f" without it; the rotation fitted on the other {100 * (1 - alignment.HOLDOUT_FRACTION):.0f} % of the samples: "
                       f"{hold['rotation_deg']:.2f} deg)"), info
    return True, "", info


def _add_model_misfit(candidates: dict[str, FitResult], verdicts: dict[str, Verdict], rec: Recording,
                      max_heading_error_deg: float, references: dict[str, tuple[FitResult, dict]]) -> None:
    """Add to a simpler model's predicted heading error what its misfit costs.

    Parameter uncertainty says nothing about distortion a model cannot represent (soft iron left in by a sphere
    fit). The residual it leaves beyond the richest well-conditioned fit's is that distortion: an ellipse with
    relative semi-axis deviations +-e leaves a radial RMS of e/sqrt(2) and a heading error of up to e rad, so the
    misfit costs about sqrt(2) * excess_rms / F. It is a lower bound (it cannot see a rotation).
    """
    reference = None
    for name in ("full-accel", "full"):
        fit, q = references[name] if name in references else \
            (candidates.get(name), verdicts[name].quality if name in verdicts else {})
        if fit is not None and q.get("condition_number", np.inf) <= MAX_CONDITION_NUMBER \
                and q.get("determinant", -1) > 0:
            reference, ref_fit, ref_q = name, fit, q
            break
    if reference is None:
        return
    ref_rms = ref_q["radial_rms"]
    for name, fit in candidates.items():
        if fit.n_params >= ref_fit.n_params:
            continue
        excess = math.sqrt(max(verdicts[name].quality["radial_rms"] ** 2 - ref_rms ** 2, 0.0))
        misfit_deg = math.degrees(math.sqrt(2.0) * excess / fit.field_strength)
        problems, q = verdicts[name].problems, verdicts[name].quality
        pred = q.get("predicted_heading_error_deg") or {}
        pred["from_model_misfit"] = misfit_deg
        pred["misfit_reference_model"] = reference
        for key in ("level", "tilt30"):
            if pred.get(key) is not None:
                pred[f"{key}_from_parameters"] = pred[key]
                pred[key] = math.hypot(pred[key], misfit_deg)
        worst = max((pred[k] for k in ("level", "tilt30") if pred.get(k) is not None), default=misfit_deg)
        if worst > max_heading_error_deg:
            # the misfit is the root cause: it also correlates the residuals, which inflated the parameter part
            problems[:] = [p for p in problems if "determine it too poorly" not in p]
            problems.append(f"it cannot represent the distortion in the data: predicted heading error {worst:.3g} "
                            f"deg > {max_heading_error_deg:g} deg (its residual exceeds the {reference} model's); "
                            f"{_MORE_DATA.replace('a simpler', 'a richer')}")


def _fit(model: str, rec: Recording, static: np.ndarray, field_strength: float | None, progress) -> FitResult:
    module = estimators.get(model)
    accel = None
    if module.NEEDS_ACCEL:
        accel = np.where(static[:, None], rec.accel_mps2, np.nan)
    return module.fit(rec.mag, accel=accel, field_strength=field_strength, progress=progress)


def run_calibration(recording: Recording, *, model: str = "auto", field_strength: float | None = None,
                    use_accel: bool = True, max_heading_error_deg: float = MAX_HEADING_ERROR_DEG,
                    progress: Callable[[float], None] | None = None) -> CalibrationRun:
    """Calibrate a recording; raise FitRefused (with the reason and what to do) when the data cannot support it.

    ``model``: auto (the richest model the data support), minmax, sphere, axis or full. ``full`` uses the
    accelerometer (model full-accel: W includes the magnetometer-to-accelerometer rotation) whenever the recording
    has one and ``use_accel`` is true. ``field_strength`` (in the recording's units) fixes |calibrated field|;
    default: the fitted radius.
    """
    if model not in MODELS:
        raise InputError(f"unknown model {model!r}; use one of: {', '.join(MODELS)}")
    if not (math.isfinite(max_heading_error_deg) and max_heading_error_deg > 0):
        raise InputError(f"--max-heading-error must be a positive number of degrees, not {max_heading_error_deg}")
    if field_strength is not None:
        _check_field_strength(field_strength, recording.units)
    cleaned = clean(recording)
    rec = cleaned.recording
    notes = list(cleaned.notes)
    static = quasi_static_mask(rec) if use_accel else np.zeros(len(rec), dtype=bool)
    has_gravity = use_accel and rec.has_accel and int(static.sum()) >= MIN_STATIC_SAMPLES
    if use_accel and rec.has_accel and not has_gravity:
        notes.append(f"only {int(static.sum())} quasi-static accelerometer samples (need {MIN_STATIC_SAMPLES}): "
                     "the magnetometer-to-accelerometer rotation cannot be estimated")

    requested = model
    if model == "full" and has_gravity:
        model = "full-accel"
    if model == "full-accel" and not has_gravity:
        if not rec.has_accel:
            raise FitRefused("model full-accel needs an accelerometer; the recording has none: use --model full")
        if not use_accel:
            raise FitRefused("model full-accel needs the accelerometer, which --no-accel switched off")
        raise FitRefused(f"model full-accel needs at least {MIN_STATIC_SAMPLES} quasi-static accelerometer samples, "
                         f"the recording has {int(static.sum())}: hold the sensor still in each orientation for a "
                         "moment, or use a magnetometer-only --model")
    smallest = "sphere" if model == "auto" else model  # auto can fall back as far as the sphere
    require_samples(rec, MIN_SAMPLES[smallest], smallest)

    yaw_only, why = _is_yaw_only(rec, static)
    if yaw_only and model not in ("minmax",):
        raise FitRefused(f"coverage too poor: the recording is a yaw-only turn or hardly moves ({why}), which "
                         "cannot determine the Z offset or scale; tip the sensor through all orientations, or use "
                         "the procedure for vehicles that cannot be tipped over: 'compasscal vehicle --help'")

    # the models to try, richest first; "full" asked for with an accelerometer falls back to the
    # magnetometer-only fit when the data do not support the rotation
    if model == "auto":
        order = (["full-accel"] if has_gravity else []) + ["full", "axis", "sphere"]
    elif model == "full-accel" and requested == "full":
        order = ["full-accel", "full"]
    else:
        order = [model]
    candidates: dict[str, FitResult] = {}
    verdicts: dict[str, Verdict] = {}
    stages = len(order) + 1  # every candidate fit, then the checks

    def stage(k: int):
        return None if progress is None else (lambda f: progress((k + min(max(f, 0.0), 1.0)) / stages))

    for k, name in enumerate(order):
        if len(rec) < MIN_SAMPLES[name]:
            continue
        fit = _fit(name, rec, static, field_strength, stage(k))
        candidates[name] = fit
        verdicts[name] = _judge(fit, rec, max_heading_error_deg, static)
    references: dict[str, tuple[FitResult, dict]] = {}
    if "full" not in candidates and model in ("minmax", "sphere", "axis") and len(rec) >= MIN_SAMPLES["full"]:
        # a simpler model asked for is still measured against the full one: what it leaves out costs heading
        ref = _fit("full", rec, static, field_strength, None)
        references["full"] = (ref, _judge(ref, rec, max_heading_error_deg, static).quality)
    _add_model_misfit(candidates, verdicts, rec, max_heading_error_deg, references)
    # coverage of the field directions as the first well-conditioned fit calibrates them
    sound = [f for n, f in candidates.items() if verdicts[n].quality.get("condition_number", np.inf) <= MAX_CONDITION_NUMBER
             and verdicts[n].quality.get("determinant", -1) > 0]
    reference = candidates.get("full") if "full" in candidates and candidates["full"] in sound else \
        (sound[0] if sound else next(iter(candidates.values()), None))
    cov_field = quality.coverage(reference.calibrated(rec.mag) if reference is not None else rec.mag,
                                 rec.accel_mps2[static] if has_gravity else None)
    for name in candidates:
        if cov_field.field_fraction < MIN_COVERAGE[name]:
            verdicts[name].problems.append(f"coverage {100 * cov_field.field_fraction:.0f}% of the sphere is below the "
                                     f"{100 * MIN_COVERAGE[name]:.0f}% the {name} model needs; {_MORE_DATA}")
    usable = [n for n in candidates if not verdicts[n].problems]
    rotation_check: dict = {}
    if "full-accel" in usable and len(order) > 1:
        supported, why, rotation_check = _rotation_supported(rec, static, "full" in usable)
        if not supported:
            usable.remove("full-accel")
            notes.append(f"{'auto' if model == 'auto' else 'full'}: the magnetometer-to-accelerometer rotation is "
                         f"not used: {why}")
    elif "full-accel" in usable:
        # asked for by name: used as asked, but checked all the same, and the user is told if it does not hold up
        supported, why, rotation_check = _rotation_supported(rec, static, True)
        if not supported:
            notes.append(f"full-accel was asked for, but the magnetometer-to-accelerometer rotation it applies does "
                         f"not hold up: {why}; --model full would leave it out")
    if not usable:
        first = order[0]
        if model != "auto" and first in verdicts:
            missing = cov_field.missing_attitudes or cov_field.missing_field_regions
            hint = f" (missing: {', '.join(missing)})" if missing else ""
            raise FitRefused(f"model {requested}: {verdicts[first].problems[0]}{hint}")
        by_reason: dict[str, list[str]] = {}
        for n in candidates:
            if verdicts[n].problems:
                by_reason.setdefault(verdicts[n].problems[0], []).append(n)
        reasons = "; ".join(f"{', '.join(names)}: {reason}" for reason, names in by_reason.items())
        raise FitRefused(f"no model is supported by the data ({reasons or 'too few samples'})")
    if "full-accel" in usable:
        chosen = "full-accel"
    else:
        chosen = min(usable, key=lambda n: verdicts[n].quality["bic"])
    for n in order[:order.index(chosen)]:
        if n not in verdicts:
            continue
        if verdicts[n].problems:
            notes.append(f"{'auto' if model == 'auto' else model}: {n} model not used: {verdicts[n].problems[0]}")
        elif n != "full-accel":
            notes.append(f"auto: {n} model not used: its extra parameters do not improve the fit enough (BIC)")
    if progress is not None:
        progress(1.0)
    fit = candidates[chosen]
    q = verdicts[chosen].quality
    if chosen in ("sphere", "axis") and ("full" in verdicts and not verdicts["full"].usable):
        unseen = "soft iron and scale factors" if chosen == "sphere" else "soft iron (axis coupling)"
        notes.append(f"fell back to the {chosen} model: these data do not determine the {unseen}; their effect is "
                     "not in the predicted heading error (a few % of soft iron costs several degrees) -- check the "
                     "heading against a known reference or record more orientations")
    if chosen == "minmax":
        notes.append("min/max (the paper's eq. 7) has no uncertainty estimate: its extremes are noise peaks and it "
                     "assumes every axis was pointed along the field; the predicted heading error is unknown")
    if fit.frame == "accelerometer":
        rotation = polar_rotation_deg(fit.matrix)
        q["rotation_deg"] = rotation
        if rotation > MAX_PLAUSIBLE_ROTATION_DEG:
            notes.append(f"the magnetometer's axes are rotated {rotation:.1f} deg against the accelerometer's: check "
                         "the axis mapping (--axes / --accel-axes); a mirrored axis shows up as a rotation near 180 "
                         "deg with the dip's sign reversed" + (f" (fitted dip {fit.dip_deg:+.1f} deg)"
                                                               if fit.dip_deg is not None else ""))
    if recording.metadata.get("units_source") == "default":
        notes.append("no unit given or found in the header: readings taken as raw counts, so the field strength "
                     "cannot be checked for plausibility; pass --units if they are uT, gauss, ...")
    if fit.frame == "sensor":
        advice = ("these data did not validate it (see the note above)" if rotation_check.get("holdout") or
                  (rotation_check and not rotation_check.get("observability", {}).get("rotation_observable", True))
                  else "fit it with an accelerometer (--model full with ax, ay, az) to estimate it")
        notes.append("magnetometer-only fit: the rotation between magnetometer and body (accelerometer) axes is "
                     "unknown; 1-2 deg of misalignment, common on real boards, costs up to ~3 deg of heading; "
                     + advice)
    q.update(cov_field.to_dict())
    if rotation_check:
        q["rotation_check"] = rotation_check
    q.update({"n_samples": len(rec), "n_input_samples": len(recording), "n_quasi_static": int(static.sum()),
              "dropped": dict(rec.dropped), "model_requested": requested})
    if fit.dip_deg is not None:
        q["dip_deg"] = fit.dip_deg
    q["candidates"] = {n: {"bic": verdicts[n].quality["bic"], "refused": verdicts[n].problems[:1],
                           "field_scatter_pct": verdicts[n].quality["field_scatter_pct"]} for n in candidates}
    warnings = notes + list(fit.warnings)
    cal = Calibration(offset=fit.offset, matrix=fit.matrix, field_strength=fit.field_strength, units=rec.units,
                      model=chosen, quality=q, frame=fit.frame, covariance=fit.covariance, warnings=warnings,
                      metadata={"source": recording.source, "n_samples": len(rec)})
    return CalibrationRun(calibration=cal, recording=rec, fit=fit, candidates=candidates, static_mask=static,
                          coverage=cov_field, notes=notes)


def calibrate(recording: Recording, **options) -> Calibration:
    """Calibrate a recording and return the Calibration (see ``run_calibration`` for the options)."""
    return run_calibration(recording, **options).calibration
