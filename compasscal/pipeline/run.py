"""The calibration run: clean -> check samples and coverage -> fit -> judge -> choose -> (lag: refit) -> Calibration.

Like ArduPilot's CompassCalibrator, every decision has a named threshold, and a refusal says which one failed
and what to do. Estimators only fit; this package decides whether the fit is good enough to hand out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from .. import estimators
from ..quality import figures as quality
from ..data.calibration import Calibration, CalibrationQuality, Frame, Model
from ..heading.conventions import check_conventions
from ..core.errors import FitRefused, InputError
from ..estimators.base import FitResult
from ..io.csv_stream import THINNED
from ..core.limits import EARTH_FIELD_UT
from ..data.preprocess import Cleaned, clean, quasi_static_mask
from ..data.recording import Recording
from ..core.units import likely_units
from .attitudes import is_yaw_only
from .consistency import RESIDUAL_IN_PREDICTION_RATIO, misfit_warning
from .dip_sign import given_dip_sign
from . import kinematic
from . import identity
from .identity import identity_check
from .inputs import check_field_strength, check_magnitude
from .judge import (MAX_HEADING_ERROR_DEG, MIN_STATIC_SAMPLES, MORE_DATA, Verdict, add_model_misfit, late_refusal,
                    add_unresolved_iron, field_ut, judge, sound)
from . import assumed_dip, choice, choice_notes, lag, model_order, prediction, refusal, samples, segments
from . import represent as represented
from .lag import LAG_MIN_SAMPLES, LAG_SIGNIFICANCE_SIGMA
from .prediction import complete_prediction
from .rotation import mounting, rotation_supported

#: usable samples each model needs: its parameters and enough residual dof to estimate the noise (pipeline.samples)
MIN_SAMPLES = samples.MIN_SAMPLES
#: coverage the magnetometer-only ellipsoid models need (share of the ~100 equal-area cells)
MIN_COVERAGE = {"minmax": 0.0, "sphere": 0.15, "axis": 0.2, "full": 0.25, "full-accel": 0.0}
MODELS = ("auto",) + estimators.MODEL_NAMES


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


@dataclass
class _Pass:
    """One pass of fitting and judging over a (possibly lag-compensated) recording."""

    rec: Recording
    static: np.ndarray
    notes: list[str]
    order: list[str]
    candidates: dict[str, FitResult]
    verdicts: dict[str, Verdict]
    coverage: quality.Coverage
    rotation_check: dict
    chosen: str
    choice: choice.Choice
    usable: list[str]
    #: the recording the pass cleaned (a long one is redone from it on all samples where the sample misled)
    source: Recording | None = None
    #: the fits and verdicts the model misfit measures each candidate against (``judge.add_model_misfit``)
    misfit_refs: dict[str, tuple[FitResult, Verdict]] = field(default_factory=dict)
    #: the richer fits a model asked for by name is judged beside (``model_order.reference_models``), as finally judged
    references: dict[str, tuple[FitResult, Verdict]] = field(default_factory=dict)
    #: the representative sample the candidates were judged on (a long recording) and its quasi-static mask
    sample: Recording | None = None
    sample_static: np.ndarray | None = None
    #: fits the rotation check made on its training rows of the judged rows (``rotation_supported``), for reuse
    train_fits: dict = field(default_factory=dict)
    #: the cleaning ``rec`` came from (a redo and the lag-compensated pass start from it, not cleaned again)
    cleaning: Cleaned | None = None

    def judged(self) -> tuple[Recording, np.ndarray]:
        """The rows that judge and choose: the representative sample of a long recording, else every row."""
        if self.sample is None or self.sample_static is None:
            return self.rec, self.static
        return self.sample, self.sample_static


def _fit(model: str, rec: Recording, static: np.ndarray, field_strength: float | None, progress,
         rows: np.ndarray | None = None) -> FitResult:
    module = estimators.get(model)
    mag = rec.mag if rows is None else rec.mag[rows]
    accel = None
    if module.NEEDS_ACCEL:
        assert rec.accel_mps2 is not None  # a model that needs one is a candidate only with an accelerometer
        accel = np.where(static[:, None], rec.accel_mps2, np.nan)
        accel = accel if rows is None else accel[rows]
    return module.fit(mag, accel=accel, field_strength=field_strength, progress=progress)


def _fit_pass(recording: Recording, model: str, field_strength: float | None, use_accel: bool,
              max_heading_error_deg: float, progress, represent: bool = True, cleaned: Cleaned | None = None) -> _Pass:
    cleaned = clean(recording) if cleaned is None else cleaned
    rec = cleaned.recording
    notes = list(cleaned.notes)
    static = quasi_static_mask(rec) if use_accel else np.zeros(len(rec), dtype=bool)
    rows = represented.representative_rows(len(rec)) if represent else None   # a long recording's (represent)
    n_total = None if rows is None else len(rec)
    judged, judged_static = (rec, static) if rows is None else (rec.select(rows), static[rows])
    where = "the recording" if rows is None else f"the representative sample of {len(judged)} rows the fits use"
    order, has_gravity = model_order.model_order(model, rec, judged_static, use_accel, where)
    if use_accel and rec.has_accel and not has_gravity:
        notes.append(f"only {int(judged_static.sum())} quasi-static accelerometer samples in {where} (need "
                     f"{MIN_STATIC_SAMPLES}): the magnetometer-to-accelerometer rotation cannot be estimated")
    smallest = "sphere" if model == "auto" else model  # auto can fall back as far as the sphere
    refusal.require_samples(rec, smallest, recording)
    yaw_only, why = is_yaw_only(judged, judged_static, MIN_STATIC_SAMPLES)
    if yaw_only and model != "minmax":
        raise FitRefused(f"coverage too poor: the recording is a yaw-only turn or hardly moves ({why}), which "
                         "cannot determine the Z offset or scale; tip the sensor through all orientations, or "
                         + refusal.turn_only_hint(recording))
    # a simpler model asked for by name is judged as auto judges it: beside the richer fits auto would make on the
    # same samples (never handed out), with the same misfit, coverage gate and iron bound (issue 20: a by-name sphere
    # whose full fit was refused for coverage in auto stated 0.43 deg for 1.77 realised; issue 22: 2.2 for 7)
    shadow = model_order.reference_models(model, has_gravity)
    fits: dict[str, FitResult] = {}
    verdicts: dict[str, Verdict] = {}
    stages = len(order) + 1 + (rows is not None)  # every candidate fit, (the chosen one on all samples,) the checks
    for name in shadow + order:
        if len(rec) < MIN_SAMPLES[name]:
            continue
        stage = _stage(progress, order.index(name), stages) if name in order else None
        fits[name] = _fit(name, judged, judged_static, field_strength, stage)
        verdicts[name] = judge(fits[name], judged, max_heading_error_deg, judged_static, n_total)
    add_model_misfit(fits, verdicts, max_heading_error_deg, {})
    # the misfit's references as they were judged (before coverage and rotation add reasons of their own)
    misfit_refs = {n: (fits[n], Verdict(list(verdicts[n].problems), verdicts[n].quality)) for n in fits}
    cov_field = _field_coverage(rec, static, has_gravity, fits, verdicts, rows)
    covered = samples.gate_coverage(cov_field, len(rec))   # at the resolution len(rec) samples resolve
    for name in fits:
        if covered < MIN_COVERAGE[name]:
            verdicts[name].problems.append(f"coverage {100 * covered:.0f}% of the sphere is below "
                                           f"the {100 * MIN_COVERAGE[name]:.0f}% the {name} model needs; {MORE_DATA}")
    add_unresolved_iron(fits, verdicts, max_heading_error_deg, {})   # after coverage
    references = {n: (fits[n], verdicts.pop(n)) for n in shadow if n in fits}   # as finally judged
    candidates = {n: fits[n] for n in order if n in fits}
    usable = [n for n in candidates if verdicts[n].usable]
    rotation_check: dict = {}
    train_fits: dict = {}
    if "full-accel" in usable:
        inflation = verdicts["full-accel"].quality.get("covariance_inflation", 1.0)
        supported, why, rotation_check = rotation_supported(judged, judged_static, candidates["full-accel"],
                                                            inflation, train_fits)
        rotation_check["supported"] = supported
        if not supported and (len(order) > 1 or not rotation_check["observability"]["rotation_observable"]):
            usable.remove("full-accel")   # a refusal reason of its own (asked for by name: unobservable, its error
            # unknown: broad_09, broad_31 applied 24 and 90 deg for 22 and 31 deg realised; tuning set)
            verdicts["full-accel"].problems.append(f"its magnetometer-to-accelerometer rotation is not used: {why}"
                                                   + ("; --model full fits without it" if len(order) == 1 else ""))
        elif not supported:
            # asked for by name: used as asked, but checked all the same, and the user is told it does not hold up
            notes.append(f"full-accel was asked for, but the magnetometer-to-accelerometer rotation it applies does "
                         f"not hold up: {why}; --model full would leave it out")
    if not usable:
        raise refusal.no_model(model, order, verdicts, cov_field, recording)
    # BIC first: the first pass's fit serves to measure the lag, and the held-back choice (``_choose``) runs once,
    # on the pass that is handed out (twice, it made auto 30 % slower on a lag-compensated 1e6-row recording)
    chosen = model_order.by_bic(usable, verdicts)
    p = _Pass(rec, static, notes, order, candidates, verdicts, cov_field, rotation_check, chosen,
              choice.Choice(chosen, {}), usable, recording, misfit_refs, references, train_fits=train_fits,
              cleaning=cleaned)
    return p if rows is None else replace(p, sample=judged, sample_static=judged_static)


def _stage(progress, k: int, stages: int):
    """The progress callback of stage ``k`` of ``stages`` (None without one)."""
    return None if progress is None else (lambda f: progress((k + min(max(f, 0.0), 1.0)) / stages))


def _on_every_row(p: _Pass, model: str, field_strength: float | None, use_accel: bool,
                  max_heading_error_deg: float, progress) -> _Pass:
    """A long recording: the model chosen on the sample (only it) fitted on all samples and judged on the same sample
    rows as the others (its figures beside theirs); where that verdict refuses it, the sample misled and the whole
    run is redone on all samples (slower, never wrong)."""
    if p.sample is None or p.source is None:
        return p
    sample, sample_static = p.judged()
    every = _fit(p.chosen, p.rec, p.static, field_strength, _stage(progress, len(p.order), len(p.order) + 2))
    verdict = judge(every, sample, max_heading_error_deg, sample_static, len(p.rec))
    add_model_misfit({p.chosen: every}, {p.chosen: verdict}, max_heading_error_deg,
                     {n: fv for n, fv in p.misfit_refs.items() if n != p.chosen})
    iron_refs = {**p.references, **{n: (p.candidates[n], p.verdicts[n]) for n in p.candidates}}
    add_unresolved_iron({p.chosen: every}, {p.chosen: verdict}, max_heading_error_deg,
                        {n: fv for n, fv in iron_refs.items() if n != p.chosen})   # as the sample judged them
    if not verdict.usable:
        return _choose(_fit_pass(p.source, model, field_strength, use_accel, max_heading_error_deg, None,
                                 represent=False, cleaned=p.cleaning), model)
    return replace(p, candidates={**p.candidates, p.chosen: every}, verdicts={**p.verdicts, p.chosen: verdict},
                   notes=p.notes + [represented.sample_note(len(sample), len(p.rec))])


def _choose(p: _Pass, model: str) -> _Pass:
    """auto's choice among the usable magnetometer-only models on the held-back criterion (``pipeline.choice``),
    on the rows that judge (a long recording's representative sample: its fits are the sample's)."""
    if model != "auto" or not choice.HELD_BACK_CHOICE:
        return p
    rec, _ = p.judged()
    made = choice.by_heading(rec, p.usable, model_order.bics(p.usable, p.verdicts), _refit(p), p.chosen)
    return replace(p, chosen=made.chosen, choice=made)


def _refit(p: _Pass) -> Callable[[str, np.ndarray], FitResult]:
    """``refit(model, rows)``: the model fitted on those of the judged rows, as ``_fit`` makes it: the rotation
    check's fit where it made the same one (``_Pass.train_fits``), else fitted."""
    rec, static = p.judged()

    def refit(name: str, rows: np.ndarray) -> FitResult:
        if name in p.train_fits and np.array_equal(rows, p.train_fits["rows"]):
            return p.train_fits[name]
        return _fit(name, rec, static, None, None, rows)
    return refit


def _train_fits(p: _Pass) -> Callable[[str, np.ndarray], FitResult]:
    """``_refit``'s fits on the identity check's training rows, each model fitted once: the held-back choice's
    where it made it (``choice.Choice.refit``), else fitted and kept (the held-back model misfit's full fit is the
    identity check's where full was chosen)."""
    refit = _refit(p)
    made: dict[str, tuple[np.ndarray, FitResult]] = {}

    def train_fit(name: str, rows: np.ndarray) -> FitResult:
        if name not in made or not np.array_equal(rows, made[name][0]):
            made[name] = rows, p.choice.refit(name, rows, lambda r: refit(name, r))
        return made[name][1]
    return train_fit


def _field_coverage(rec, static, has_gravity, candidates, verdicts, rows=None) -> quality.Coverage:
    """Coverage of the field directions as the first well-conditioned fit calibrates them (full preferred), of all
    samples (``rows``: a representative sample, looked at first)."""
    fine = [n for n in candidates if sound(verdicts[n])]
    name = "full" if "full" in fine else (fine[0] if fine else next(iter(candidates), None))
    accel, accel_rows = (rec.accel_mps2, static) if has_gravity else (None, None)
    if name is not None and rows is not None:   # a long recording: the sample's field first, the rest if needed
        fit = candidates[name]
        counts = quality.sampled_cell_counts(len(rec), rows, lambda at: fit.calibrated(rec.mag[at]))
        return quality.coverage(None, accel, accel_rows, rows, field_counts=counts)
    field_body = candidates[name].calibrated(rec.mag) if name is not None else rec.mag
    return quality.coverage(field_body, accel, accel_rows, rows)


def run_calibration(recording: Recording, *, model: str = "auto", field_strength: float | None = None,
                    use_accel: bool = True, max_heading_error_deg: float = MAX_HEADING_ERROR_DEG,
                    progress: Callable[[float], None] | None = None, dip_deg: float | None = None) -> CalibrationRun:
    """Calibrate a recording; raise FitRefused (with the reason and what to do) when the data cannot support it.

    ``model``: auto (the richest model the data support, and the input unchanged when no fit beats it on held-back
    samples), minmax, sphere, axis, full (always the magnetometer-only symmetric fit: no rotation to the body) or
    full-accel (the joint fit with the accelerometer: W includes the magnetometer-to-accelerometer rotation).
    ``field_strength`` (in the recording's units) fixes |calibrated field|; default: the fitted radius.

    With a gyro and time stamps, the magnetometer's lag behind the gyro is measured after a first fit; when it
    is at least LAG_MIN_SAMPLES of a sample and LAG_SIGNIFICANCE_SIGMA of its standard errors, the magnetometer
    is resampled onto the gyro's instants and refitted; the lag is in ``quality["mag_lag_s"]`` (heading pairs so).

    ``dip_deg``: the site's magnetic inclination the user knows (--dip-deg): where the recording does not measure the
    dip, the prediction is stated and judged at |dip_deg| (``assumed_dip.source_and_dip``), else the measured one is
    used and a given one far from it is warned about.
    """
    if model not in MODELS:
        raise InputError(f"unknown model {model!r}; use one of: {', '.join(MODELS)}")
    if not (math.isfinite(max_heading_error_deg) and max_heading_error_deg > 0):
        raise InputError(f"--max-heading-error must be a positive number of degrees, not {max_heading_error_deg}")
    if field_strength is not None:
        check_field_strength(field_strength, recording.units)
    check_magnitude(recording)
    given = assumed_dip.check_given_dip(dip_deg)
    # read where the dip is chosen (judge.judge), on every sample the pass selects; set from this call's dip_deg
    # alone, so that a recording handed back by an earlier run (CalibrationRun.recording) carries no given dip
    metadata = {k: v for k, v in recording.metadata.items() if k != assumed_dip.GIVEN_DIP}
    if given is not None and dip_deg is not None:   # signed: judge takes |dip|, _finish judges its sign
        metadata[assumed_dip.GIVEN_DIP] = float(dip_deg)
    recording = replace(recording, metadata=metadata)
    args = (model, field_strength, use_accel, max_heading_error_deg)
    first = _fit_pass(recording, *args, progress)
    # the calibrated field only where a lag can be measured (gyro and time): 20 ms per 1e6 rows otherwise unused
    timed = first.rec.gyro_rad_s is not None and first.rec.t_s is not None
    lag_info, compensate = lag.measure(first.rec, first.candidates[first.chosen].calibrated(first.rec.mag)
                                       if timed else first.rec.mag)
    p = first
    if compensate is not None:
        # refit (referee F3, tuning set): iron barely moves (model columns within 0.05 deg), the gyro's rotation does:
        # without the refit the headline summed 1.1 deg better, all broad_31 (6.18 -> 4.93, its rotation moved 1.6 deg
        # to absorb the lag), and lag-removed (PX4: EKF2_MAG_DELAY) 1.9 deg worse (broad_31 3.02 -> 3.78, broad_35
        # magnet 3.69 -> 4.43, broad_03 2.43 -> 2.74): the rotation is the mounting only on time-aligned data
        try:
            again = lag.shifted_cleaning(first.cleaning, compensate)   # the cleaned rows, not the input's
            p = _fit_pass(again.recording, *args, None, cleaned=again)
            lag_info["compensated"] = True
        except FitRefused as exc:
            first.notes.append(lag.refused_note(compensate, exc))
    p = _on_every_row(_choose(p, model), *args, progress if p is first else None)
    if progress is not None:
        progress(1.0)
    refused = None
    while True:   # auto: a model refused by its completed prediction gives way to the next (judge.late_refusal)
        try:
            return _finish(p, recording, model, lag_info, max_heading_error_deg, use_accel)
        except refusal.IdentityRefused as exc:   # the input as it stands: final (every model lost to it)
            raise refusal.for_input(refused or exc, recording) from None
        except FitRefused as exc:
            refused, rest = refused or exc, [n for n in p.usable if n != p.chosen] if model == "auto" else []
            rest = rest and late_refusal(p.chosen, str(exc), p.candidates, p.verdicts, rest, max_heading_error_deg)
            if not rest:
                raise refusal.for_input(refused, recording) from None
            c = model_order.by_bic(rest, p.verdicts)
            p = _on_every_row(_choose(replace(p, usable=rest, chosen=c, choice=choice.Choice(c, {})), model),
                              *args, None)


def _kinematic_rotation(rec: Recording, fit: FitResult, q: dict, notes: list[str]) -> tuple[FitResult, Frame]:
    """auto's sensor-frame fit with the magnetometer-to-body rotation the gyro measures, where it holds up."""
    check = kinematic.rotation_check(rec, fit)
    q["kinematic_rotation"] = kinematic.public(check)
    if "rotation_deg" in check:
        notes.append(kinematic.note(check))
    if not check["apply"]:
        return fit, fit.frame
    notes[:] = [n for n in notes if not n.startswith("magnetometer-only fit: the rotation")]
    rotated = kinematic.rotated_fit(fit, check["theta_rad"], check["covariance"])
    q["mounting"], _ = mounting(rotated.matrix, None)
    q["rotation_deg"] = q["mounting"]["rotation_deg"]
    return rotated, rotated.frame


def _finish(p: _Pass, recording: Recording, model: str, lag_info: dict,
            max_heading_error_deg: float, use_accel: bool = True) -> CalibrationRun:
    rec, chosen = p.rec, p.chosen
    judged, _ = p.judged()   # what decides and what scales: a long recording's sample
    fit = p.candidates[chosen]
    q = p.verdicts[chosen].quality
    notes = p.notes + choice_notes.choice_notes(p, model)
    mount_note = None
    if fit.frame == "accelerometer":
        q["mounting"], mount_note = mounting(fit.matrix, fit.dip_deg)
        q["rotation_deg"] = q["mounting"]["rotation_deg"]
        if mount_note:
            notes.append(mount_note)
    # an accelerometer that rests mostly "upside down" logs the gravity direction, not specific force: without a
    # location the fitted dip cannot prove it, so the data's own sign is the warning (it names --accel-sign); a gyro
    # that does not turn with the fitted field (mirrored axes, wrong gyro units) refuses the input where the heading
    # takes the field in the accelerometer's (the IMU's) axes; without an accelerometer (none, --no-accel) a rotation
    # to the gyro is legitimate: a warning. On every row (contiguous: a long recording's sample blocks are too short
    # for the gyro's pairs at high rates)
    notes.extend(check_conventions(rec, field_body=fit.calibrated(rec.mag), refuse_gyro=True,
                                   sensor_frame=not use_accel or rec.accel_mps2 is None))
    thinned = recording.metadata.get(THINNED)
    if thinned:
        notes.append(f"fitted on {thinned['kept']} of the {thinned['rows']} rows read ({100 * thinned['fraction']:.3g} "
                     "%, a pseudo-random selection by reading: repeats stay together); the predicted heading error "
                     "is that of the rows fitted")
    if recording.metadata.get("units_source") == "default":
        physical = [(u, ut) for u, ut in likely_units(q.get("fitted_radius", math.nan), rec.units)
                    if not u.startswith("counts")]
        guess = (f" (the fitted field would be {physical[0][1]:.3g} uT in {physical[0][0]}: --units "
                 f"{physical[0][0]} if that is their unit)" if physical else "")
        notes.append("no unit given or found in the header: readings taken as raw counts, so the field strength "
                     f"cannot be checked for plausibility; pass --units if they are uT, gauss, ...{guess}")
    offset, matrix, field_strength, name, frame = fit.offset, fit.matrix, fit.field_strength, chosen, fit.frame
    own: tuple[FitResult, Verdict] | None = None   # the input kept as it stands, judged as a candidate
    if model == "auto":
        cost = choice.heading_cost(p.choice, judged)   # on the rows the choice was made on, reusing its fits
        train_fit = _train_fits(p)
        check = identity_check(judged, lambda rows: train_fit(chosen, rows), cost,
                               choice.identity_gate(p.choice, judged))
        if check is not None:
            q["identity_check"] = check
            if check["keep_input"]:
                notes.insert(0, identity.note(check, chosen))
                own = identity.judged_as_candidate(
                    rec, judged, p.judged()[1], None if p.sample is None else len(rec),
                    identity.held_back_model_misfit(judged, lambda rows: train_fit(Model.FULL, rows)),
                    max_heading_error_deg)
                offset, matrix, name, frame = own[0].offset, own[0].matrix, Model.IDENTITY, Frame.SENSOR
                field_strength = own[0].field_strength
                # the record states the input's own figures (a copy: the turned-down fit's verdict keeps its own)
                q = {k: v for k, v in q.items() if k not in ("parameter_std", "mounting", "rotation_deg")}
                q.update(own[1].quality)
                notes = [n for n in notes if n != mount_note]   # the turned-down fit's mounting, not the input's
        # --no-accel: no rotation into the IMU (gyro = accelerometer) frame, the gyro's measure of it included
        if use_accel and name != "identity" and fit.frame == "sensor" and kinematic.usable(rec):
            fit, frame = _kinematic_rotation(rec, fit, q, notes)
            matrix = fit.matrix
    # the prediction's parts are those of what is handed out: for the input kept as it stands its own, none of the
    # fit the identity check turned down (``prediction.identity_prediction``)
    stated_fit, stated_q = (own[0], own[1].quality) if own is not None else (p.candidates[chosen], q)
    base = stated_q.get("predicted_heading_error_deg") or {}
    lag_notes, lag_deg, unpredicted = lag.notes_and_cost(lag_info, rec, lambda: stated_fit.calibrated(rec.mag),
                                                         base.get("dip_deg_assumed"))   # made only where costed
    notes += lag_notes
    unpredicted += [] if own is not None else choice_notes.unseen_by_model(p)
    if unpredicted:
        notes.append("the predicted heading error leaves out " + "; ".join(unpredicted))
    check = stated_q.get("model_check", {})
    beyond_noise = check.get("residual_to_noise_variance_ratio", 0.0) > RESIDUAL_IN_PREDICTION_RATIO
    if own is not None:
        id_check = q["identity_check"]
        floor = prediction.input_misfit_floor_pct(rec, id_check.get("scatter_identity_var_se", 0.0))
        q["predicted_heading_error_deg"] = prediction.identity_prediction(
            base, stated_fit.field_strength, lag_deg, unpredicted,
            prediction.input_misfit_pct(rec, id_check["scatter_identity_pct"]),
            prediction.recording_misfit(rec, stated_fit.calibrated, stated_fit.field_strength,
                                        base.get("dip_deg_assumed")), floor,
            check["misfit_heading_deg"] if beyond_noise else None)
        floor_deg = q["predicted_heading_error_deg"]["input_misfit_floor"]
        measured = q["predicted_heading_error_deg"]["from_input_misfit_measured"]
        if floor_deg > measured and q["predicted_heading_error_deg"]["from_input_misfit"] <= floor_deg:
            notes.append(f"the input's held-back misfit ({measured:.2g} deg beyond the noise) is below what these data "
                         f"resolve: it is stated at their resolution floor, {floor_deg:.2g} deg (the 1-sigma of that "
                         "measure); record more samples to resolve a smaller error")
    else:
        misfit, meat = prediction.measured_parts(p.rec, fit, False, base.get("dip_deg_assumed"), p.sample)
        q["predicted_heading_error_deg"] = complete_prediction(
            base, fit.matrix, fit.covariance, fit.field_strength, frame, lag_deg, unpredicted, misfit=misfit,
            meat=meat, inflation_applied=q.get("covariance_inflation", 1.0),
            rotation_covariance=prediction.rotation_covariance(fit, p.candidates[chosen]))
    pred = q["predicted_heading_error_deg"]
    notes += assumed_dip.given_dip_notes(q)
    notes += given_dip_sign(q, recording.metadata.get(assumed_dip.GIVEN_DIP), recording)
    if beyond_noise and own is None:   # the identity's is one reading of its own misfit (identity_prediction)
        # the residual's structure: far beyond the noise, what it leaves costs heading, and the prediction says so
        pred["from_residual_beyond_noise"] = check["misfit_heading_deg"]
        for key in ("level", "tilt30"):
            if pred.get(key) is not None:
                pred[key] = math.hypot(pred[key], check["misfit_heading_deg"])
            if pred.get("assumed_dip"):   # dip-free: at every dip of the span alike
                span = pred["assumed_dip"]
                span[key] = [math.hypot(v, check["misfit_heading_deg"]) for v in span[key]]
    try:
        refusal.check_stated(pred, max_heading_error_deg, name)
    except FitRefused as exc:   # a stretch recorded in another field is named, and what to do (``segments``)
        raise segments.named_in(exc, (np.asarray(rec.mag, dtype=np.float64) - offset) @ np.asarray(matrix).T,
                                rec.t_s, field_strength, pred, **segments.labels(recording.metadata)) from None
    stated = max((v for v in (pred.get("level"), pred.get("tilt30")) if v is not None), default=0.0)
    warning = misfit_warning(check, max(max_heading_error_deg, stated))
    if warning:  # a misfit the prediction does not carry, larger than what it states and than what is allowed
        notes.append(warning)
    q.update(p.coverage.to_dict())
    if p.rotation_check:
        q["rotation_check"] = p.rotation_check
    if p.choice.figures:
        q["model_choice"] = p.choice.figures
    if lag_deg is not None:
        q["lag_heading_error_deg"] = lag_deg   # what the exports state where the firmware takes no lag
    if "lag_s" in lag_info:
        q["mag_lag_s"] = lag_info["lag_s"] if lag_info["compensated"] else None
        q["mag_lag_measured_s"] = lag_info["lag_s"]
        q["mag_lag_std_s"] = lag_info["std_s"]
    q.update({"n_samples": len(rec), "n_input_samples": len(recording), "n_quasi_static": int(p.static.sum()),
              "dropped": dict(rec.dropped), "model_requested": model})
    if thinned:
        q["n_rows_read"] = thinned["rows"]
    if fit.dip_deg is not None and own is None:   # the input's dip is its own judge's (dip_deg_measured)
        q["dip_deg"] = fit.dip_deg
    q["candidates"] = {n: {"bic": v.quality.get("bic"), "refused": v.problems[:1],
                           "field_scatter_pct": v.quality.get("field_scatter_pct")} for n, v in p.verdicts.items()}
    cal = Calibration(offset=offset, matrix=matrix, field_strength=field_strength, units=rec.units, model=name,
                      quality=CalibrationQuality.from_dict(q), frame=frame,
                      covariance=None if own is not None else fit.covariance,   # the input's: not known
                      warnings=tuple(notes + list(stated_fit.warnings if own is not None else fit.warnings)),
                      metadata={"source": recording.source, "n_samples": len(rec)})
    # the fit is what is handed out: the input's own where it is kept (not the turned-down fit, whose dip and
    # parameter count the vehicle's bench would otherwise take with the input's W and offset)
    return CalibrationRun(calibration=cal, recording=rec, fit=fit if own is None else own[0], candidates=p.candidates,
                          static_mask=p.static,
                          coverage=p.coverage, notes=notes)


def run_joint_or_full(recording: Recording, **options) -> CalibrationRun:
    """The joint full-accel fit where the recording has an accelerometer and supports its rotation (observable,
    validated on held-back samples, stable), else the magnetometer-only full fit: the richest soft-iron model
    without auto's simpler fall-backs (what the vehicle workflow's bench and reference steps need)."""
    if options.get("use_accel", True) and recording.has_accel:
        try:
            run = run_calibration(recording, model="full-accel", **options)
        except FitRefused:
            run = None
        if run is not None and (run.calibration.quality.rotation_check or {}).get("supported"):
            return run
    return run_calibration(recording, model="full", **options)

