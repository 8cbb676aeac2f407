"""In-flight calibration benchmark: simulated flights against the truth, real logs against MAGFit, speed.

    .venv/bin/python benchmarks/bench_flight.py [--quick] [--logs-only] [--log NAME ...] [--still-sweep]

1. Simulated 10-min flights (``simulate --scenario flight``: hard iron up to 40 uT, +-6 % soft iron, 2-4 deg mounting
   rotation, 5-60 A with 10 uT at 40 A, 0.3 deg roll/pitch noise, ~1 deg wandering yaw error, lag 0-50 ms), several
   seeds: offset error, current-coefficient error, heading RMS over the flight (noise-free readings through the fitted
   calibration, tilt-compensated with the true roll/pitch, against the true heading), the lag estimate. Targets:
   <= 0.6 uT, <= 5 %, <= 0.35 deg.
2. The real logs in ../shared/data/logs, every compass, split by ``benchmarks/real/manifest.toml`` (judging logs
   first). One scoring for every method: 5 contiguous time blocks, each predicted by the method fitted on the other
   four (the same samples, the same disturbed segments left out for all, the same expected field -- compasscal is
   given its lag --, the same coverage weights and Huber threshold). Methods: compasscal with the model it chooses
   on the whole flight (the counterpart of MAGFit's best, whose model is picked by the whole flight's held-back
   score) and, stricter, choosing again on every training set; every MAGFit fit (``benchmarks/peers/magfit.py``,
   re-implemented from ArduPilot/WebTools MAGFit/magfit.js @04aa88d; the best *valid* fit on the held-back blocks
   is quoted, which favours MAGFit; valid by the one rule compasscal's fits get too: the firmware's limits, what the
   vehicle accepts (``compasscal.export.form`` ARDUPILOT_LIMITS / PX4_LIMITS, ``peers.magfit.firmware_valid``), on the
   fit of the whole flight, as magfit.js checks its own ranges; the best by MAGFit's own, narrower ranges is shown
   beside it), MAGFit with its fit chosen on every training set by compasscal's inner
   held-back criterion (``peers.magfit.magfit_choice``: the counterpart of compasscal's per-fold choice, with an
   additional verdict of the two per-fold columns) and the onboard calibration as logged. Three tables: the expected field at the
   magnetometer delay the log's firmware applies (headline: ArduPilot's EKF delays the compass by a fixed 40 ms
   (EKF1) or 60 ms (EKF2/3), PX4 by EKF2_MAG_DELAY; ``compasscal.flight.lag.firmware_mag_delay_s``), at no lag
   (issue 20's target) and at the lag compasscal measures on the whole flight. Target (issue 20): compasscal <=
   MAGFit's best valid fit + 1 mGauss on every compass, or a refusal where MAGFit's best is no better than the
   onboard calibration. compasscal is scored as the default export applies it (``compasscal export --format
   ardupilot``, PX4 logs ``px4``): where that export refuses the whole flight's model (a rotation the vehicle's
   parameters cannot hold), the best model it writes by compasscal's own choice rule (``exportable_choice``) is
   scored and judged, the refused one shown beside it (``NOT_EXPORTABLE``); where it refuses every model (a refusal
   of the log, e.g. a PX4 compass in residual mode -- readings that already carry the onboard calibration -- whose
   log lacks what composing the fit with that calibration needs, ``compasscal.export.px4_compose``; one the export
   composes is scored as the firmware applies it, like any other) all are scored as fitted, the verdict is
   marked "fit only" and tallied apart, as a comparison of fits, not of what a firmware applies. A flight (or a training set) that barely turned gets compasscal's still-flight fit
   (``compasscal.flight.still``: offsets at one attitude, + the current term where it varies), scored the same way.
   A log without GPS gets the same date and position for every method (``MISSING_INPUTS``,
   each figure's source named).
3. Speed: a simulated 1-hour flight at 100 Hz (360,000 samples): preparation and fit, wall time on one core.

Prints the tables (written by ``flight_tables.py`` beside it) and writes benchmarks/results_flight.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")       # "one core": before numpy loads BLAS
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE / "real"))

from compasscal.core.errors import CompassCalError  # noqa: E402
from compasscal.flight.checks import without_disturbed  # noqa: E402
from compasscal.flight.fit import (SIMPLER_WITHIN, FlightFit, coverage_weights, fit_flight,  # noqa: E402
                                   huber_rms, prepare_samples, _huber_delta)
from compasscal.flight.inputs import flight_view  # noqa: E402
from compasscal.flight.still import StillFit, fit_any  # noqa: E402
from compasscal.flight.workflow import (  # noqa: E402
    FlightRefused, _firmware_lag_s, _undetermined_lag_s, check_heading_error, count_rotation_left, not_expressible,
    to_calibration)
from compasscal.export.writer import export_text  # noqa: E402
from compasscal.io.dataflash_correction import SCALE_RANGE  # noqa: E402
from compasscal.pipeline.judge import MAX_HEADING_ERROR_DEG  # noqa: E402
from compasscal.io import read_log  # noqa: E402
from compasscal.flight.linear import STRUCTURES  # noqa: E402
from compasscal.flight.scoring import N_BLOCKS as SCORING_BLOCKS, time_blocks  # noqa: E402
from compasscal.flight import simulated_log  # noqa: E402
from compasscal.simulation.flight import simulate_flight  # noqa: E402
from compasscal.core.units import convert_field  # noqa: E402
from peers.magfit import applied, magfit_choice, magfit_fits, px4_untakeable, residual_loss  # noqa: E402
from scoring import load_manifest  # noqa: E402
from realdata import data_relative  # noqa: E402
from compasscal.export.form import ARDUPILOT_LIMITS, PX4_LIMITS, AutopilotLimits, autopilot_refusal  # noqa: E402
# the tables (flight_verdict and the per-fold names also for tests/benchmarks_real/test_bench_flight_verdicts.py)
from flight_still_sweep import still_sweep  # noqa: E402
from flight_tables import (MAGFIT_PER_FOLD, NOT_EXPORTABLE, PER_FOLD, PER_FOLD_VERDICT,  # noqa: E402,F401
                           flight_verdict, model_name, real_section, simulated_section, speed_section)

LOGS = HERE.parent / ".." / "shared" / "data" / "logs"
#: the same 5 contiguous time blocks as compasscal's inner choice (``flight.scoring.time_blocks``)
N_BLOCKS = SCORING_BLOCKS


def level_heading_deg(field_body: np.ndarray, attitude: Rotation) -> np.ndarray:
    """Magnetic heading of body-frame fields, tilt-compensated with the attitude's roll and pitch."""
    e = attitude.as_euler("ZYX")
    level = Rotation.from_euler("ZYX", np.column_stack([np.zeros(len(e)), e[:, 1], e[:, 2]])).apply(field_body)
    return np.degrees(np.arctan2(-level[:, 1], level[:, 0]))


def simulated(seeds) -> list[dict]:
    rows = []
    for seed in seeds:
        flight, truth = simulate_flight(seed=seed)
        log = simulated_log(flight)
        t0 = time.perf_counter()
        fit = fit_flight(prepare_samples(log, 0))
        dt = time.perf_counter() - t0
        clean = truth.readings(truth.true_field_body_ut, truth.current_a)
        err = level_heading_deg(fit.apply(clean, truth.current_a), truth.true_attitude) \
            - level_heading_deg(truth.true_field_body_ut, truth.true_attitude)
        err = (err + 180) % 360 - 180
        c_true = truth.coefficients_ut_per_a
        rows.append({"seed": seed, "model": fit.structure + ("+I" if fit.with_signal else ""),
                     "offset_ut": float(np.linalg.norm(fit.offset - truth.offset_ut)),
                     "coef_pct": float(np.linalg.norm(fit.coefficients - c_true) / np.linalg.norm(c_true) * 100),
                     "heading_deg": float(np.sqrt(np.mean(err ** 2))), "pred_deg": fit.predicted_heading_error_deg,
                     "lag_ms": fit.lag_s * 1e3, "lag_true_ms": truth.lag_s * 1e3, "time_s": dt})
    return rows


def subset(samples, rows: np.ndarray):
    return replace(samples, t_s=samples.t_s[rows], raw=samples.raw[rows], field_ned=samples.field_ned[rows],
                   signal=None if samples.signal is None else samples.signal[rows])


def onboard_field(samples, onboard: dict) -> np.ndarray | None:
    """The field as the autopilot corrected it (ArduPilot: DIA/ODI * ((raw + OFS) * SCALE), motor term left out);
    the logged field itself in residual mode; None when the log does not say."""
    if samples.residual_mode:
        return samples.raw
    if onboard.get("autopilot") != "ardupilot" or "diagonals" not in onboard:
        return None
    d, o = onboard["diagonals"], onboard["offdiagonals"]
    M = np.array([[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]])
    # the scale the firmware applied, as the DataFlash reader found it (``io.dataflash_correction.applied_scale``:
    # COMPASS_SCALEn where ArduPilot's have_scale_factor check passes, COMPASS_MIN/MAX_SCALE_FACTOR 0.85-1.4 in
    # CompassCalibrator.h; newer firmware has 1/1.5-1.5 in AP_Compass_config.h), else that range alone. The
    # parameter's documented "@Range: 0 1.3" (AP_Compass.cpp) is a ground-station hint the firmware does not apply
    ok = onboard.get("scale_applied", SCALE_RANGE[0] <= onboard["scale"] <= SCALE_RANGE[1])
    scale = onboard["scale"] if ok else 1.0
    return ((samples.raw + np.asarray(onboard["offsets"])) * scale) @ M.T


def heldout(samples, lag_s: float, onboard: dict, chosen: tuple[str, bool] | None,
            unexportable: tuple[str, bool] | None = None, barred: dict[str, str] | None = None,
            limits: AutopilotLimits = ARDUPILOT_LIMITS, exported=None,
            untakeable: frozenset[str] = frozenset(), odiag_loss=None, exportable=None) -> dict:
    """Per-sample held-back residual norms of every method, all fitted on the same training blocks against the same
    expected field -- the one at ``lag_s`` (compasscal is given that lag: it fits the field the scoring uses, as
    MAGFit does) -- and scored against it on the held-back block. compasscal twice: choosing its model again on
    every training set ("compasscal, choice per fold", the stricter test), and with the model it chooses on the
    whole flight (``chosen``: structure, with the interference term), refitted on every training set -- the
    counterpart of MAGFit's best valid fit, whose model is picked by the held-back score of the whole flight.
    ``unexportable``: the model chosen on the whole flight where the default export refuses it (``chosen`` is then
    the best exportable one), scored as ``NOT_EXPORTABLE``. MAGFit's validity is the rule compasscal's fits get: the
    firmware's ``limits`` (what the vehicle accepts, ``peers.magfit.firmware_valid``), checked on the fit of all the
    samples it is given (as magfit.js checks only the whole-log fit), not on every fold's; MAGFit's own ranges are
    kept beside it (``own_valid``).
    ``barred``: the models the log's firmware cannot take (``workflow.not_expressible``), not candidates of the
    per-fold choice, as of ``compasscal flight``'s (the same treatment as the headline).
    The per-fold comparison holds both methods' fold fits to the firmware's rule: MAGFit's per-fold pick is among
    its fits valid by ``limits`` on that fold, and ``exported(fit, training samples)`` refuses compasscal's per-fold
    choice where it names a reason (``export_refusal``; on a fit-only compass -- residual mode, every model refused
    for a reason of the log -- ``parameter_refusal``: the same limits on the fit's values), unless ``exportable(
    training samples, fit)`` names the model it writes instead (``exportable_choice``, as the headline's).
    ``untakeable``: MAGFit's fits whose parameters the log's firmware lacks (``peers.magfit.px4_untakeable``), not valid, as
    compasscal's export refuses such a model of its own. ``odiag_loss``: a PX4 residual whose firmware has no
    CAL_MAGn_*ODIAG (``export.px4_compose.px4_odiag_loss``): every method's fits scored as that firmware applies them
    (``applied``), MAGFit's not valid where what is dropped costs more than the export allows, as compasscal's export
    refuses its own."""
    b = samples.expected_body(lag_s)
    n = b.shape[0]
    block = time_blocks(n)
    r: dict = {}
    valid: dict[str, bool] = {}
    models: list[str] = []
    mf_models: list[str] = []
    for k in range(N_BLOCKS):
        test, train = block == k, block != k
        s_test = None if samples.signal is None else samples.signal[test]
        # compasscal's per-fold choice among the models the log's firmware takes (as MAGFit's, ``untakeable``)
        runs = [(PER_FOLD, "auto", False if "offsets + MOT" in untakeable else None)]
        runs += [(f"compasscal {st}", st, None) for st in STRUCTURES]
        runs += [("compasscal", chosen[0], chosen[1])] if chosen else []
        runs += [(NOT_EXPORTABLE, unexportable[0], unexportable[1])] if unexportable else []
        for key, structure, with_signal in runs:
            try:
                # fit_any: fit_flight, or the still-flight fit where the flight barely turned (scored the same)
                fit = fit_any(subset(samples, train), structure=structure, with_signal=with_signal,
                              drop_disturbed=False, lag_s=lag_s, not_expressible=barred)
                why = exported(fit, subset(samples, train)) if key == PER_FOLD and exported else None
                alt = exportable(subset(samples, train), fit) if why and exportable else None
                if alt:   # the best model the export writes by compasscal's own rule, as the headline's
                    fit = fit_any(subset(samples, train), structure=alt[0], with_signal=alt[1], drop_disturbed=False,
                                  lag_s=lag_s, not_expressible=barred)
                    why = exported(fit, subset(samples, train))
                if why:
                    raise CompassCalError(f"the export refuses a fold's fit: {why}")
                r.setdefault(key, np.full(n, np.nan))[test] = np.linalg.norm(
                    applied(fit.apply(samples.raw[test], s_test), fit.W, odiag_loss) - b[test], axis=1)
                if structure == "auto":   # noqa: the per-fold choice's models
                    models.append(model_name((fit.structure, fit.with_signal), isinstance(fit, StillFit)))
            except CompassCalError as err:
                r.setdefault(key + "_refused", str(err))
                if key == PER_FOLD:
                    r.setdefault("compasscal_refused", str(err))
        s_train = None if samples.signal is None else samples.signal[train]
        for mf in magfit_fits(samples.raw[train], b[train], s_train, samples.units, limits, odiag_loss):
            r.setdefault(mf.name, np.full(n, np.nan))[test] = np.linalg.norm(mf.apply(samples.raw[test], s_test)
                                                                             - b[test], axis=1)
        # MAGFit's fit chosen on this fold's training blocks by compasscal's inner criterion (magfit_choice), among
        # its fits valid on the fold, as compasscal's fold fit is held to ``exported``
        pick, _ = magfit_choice(samples.raw[train], b[train], s_train, samples.units, limits, untakeable, odiag_loss)
        if pick is None:
            r.setdefault(MAGFIT_PER_FOLD + "_refused", "no valid MAGFit fit on a fold's training blocks")
        else:
            r.setdefault(MAGFIT_PER_FOLD, np.full(n, np.nan))[test] = np.linalg.norm(
                pick.apply(samples.raw[test], s_test) - b[test], axis=1)
            mf_models.append(pick.name)
    own_valid: dict[str, bool] = {}
    for mf in magfit_fits(samples.raw, b, samples.signal, samples.units, limits, odiag_loss):
        valid[mf.name], own_valid[mf.name] = bool(mf.fw_valid) and mf.name not in untakeable, mf.valid
    ob = onboard_field(samples, onboard)
    if ob is not None:
        r["as logged"] = np.linalg.norm(ob - b, axis=1)
    return {"r": r, "valid": valid, "own_valid": own_valid, "models": models, "mf_models": mf_models}


def measures(res: dict, w: np.ndarray, delta: float, mg: float) -> dict:
    """Coverage-weighted plain RMS (MAGFit's measure) and Huber RMS of each method's held-back residual (mGauss);
    ``best``: MAGFit's lowest fit the firmware takes, ``best_own``: its lowest valid by MAGFit's own ranges."""
    out = {}
    for name, r in res["r"].items():
        if isinstance(r, str) or np.isnan(r).any():
            continue
        out[name] = (float(np.sqrt(np.sum(w * r * r) / np.sum(w))) * mg, huber_rms(r, w, delta) * mg)
    for key, rule in (("best", "valid"), ("best_own", "own_valid")):
        mf = {k: v for k, v in out.items() if res.get(rule, {}).get(k)}
        out[key] = min(mf, key=lambda k: mf[k][0]) if mf else None
    return out


def lag_cost_deg(samples, lag_s: float) -> float:
    """Heading rate times lag, RMS over the flight (deg): the heading error an unexported magnetometer lag causes at
    the flight's own turn rates (through the horizontal field; tilt rates add more through the vertical one)."""
    yaw = np.unwrap(samples.attitude(samples.t_s).as_euler("ZYX")[:, 0])
    rate = np.degrees(np.gradient(yaw, samples.t_s))
    return float(np.sqrt(np.mean((rate * lag_s) ** 2)))


#: what a log lacks for the field model, passed to every method alike, and where each figure comes from
MISSING_INPUTS = {
    "px4_sample.ulg": {
        # no GPS and no UTC time (time_ref_utc 0, no vehicle_gps_position topic); the position is the log's own
        # LPE_LAT / LPE_LON, the local position estimator's origin for navigation without GPS, set on this vehicle
        # (PX4's default is 47.397742, 8.545594); the date is not in the log: ULog (the PX4 logger) dates from
        # 2016, this one's topics (control_state, LPE) from PX4 of 2016-2017; a year's error turns the model field
        # by about 0.1 deg, below what a 69-s bench log resolves
        "date": "2017-01-01", "position_from": ("LPE_LAT", "LPE_LON"),
        "why": "no GPS: position LPE_LAT/LPE_LON (40.43, -86.93) from the log's parameters; date 2017-01-01 "
               "assumed (PX4 logger era 2016-2017; not in the log)"},
}


def _read(path: Path):
    """(FlightLog, parameters) -- the parameters name the firmware's magnetometer delay."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = read_log(path, flight=True)
    return flight_view(log), log.parameters


def _prepare(log, params: dict, name: str, inst: int):
    extra = MISSING_INPUTS.get(name, {})
    position = None
    if "position_from" in extra:
        lat, lon = (float(params[k]) for k in extra["position_from"])
        position = (lat, lon, 0.0)
    return prepare_samples(log, inst, date=extra.get("date"), position=position)


#: the three scorings: the field at the firmware's own magnetometer delay (headline), at no lag (issue 20's
#: target), and at the lag compasscal measures on the whole flight
SCORINGS = ("firmware", "lag0", "measured")


def real_logs(only: list[str] | None = None) -> list[dict]:
    """Every real log of the manifest (``only``: these names)."""
    manifest = load_manifest()
    rows = []
    names = sorted(k for k in manifest if "." in k and (not only or k in only))
    for name in sorted(names, key=lambda k: (manifest[k] != "judging", k)):
        path = LOGS / name
        base = {"log": name, "set": manifest[name], "compass": "-"}
        if not path.exists():
            rows.append(dict(base, note="not found in ../shared/data/logs"))
            continue
        try:
            log, params = _read(path)
        except CompassCalError as err:
            rows.append(dict(base, note=f"not read: {data_relative(str(err))}"))
            continue
        fw_lag_s, fw_why = log.firmware_mag_delay     # ``lag.firmware_mag_delay_s`` of the log's parameters
        for inst in sorted(log.mags):
            barred = not_expressible(log, inst)   # what the firmware cannot take: not a candidate, as in flight
            limits = PX4_LIMITS if log.format in ("ulog", "ulg") else ARDUPILOT_LIMITS   # export_refusal's format
            row = dict(base, compass=inst, inputs=MISSING_INPUTS.get(name, {}).get("why"))
            try:
                samples = _prepare(log, params, name, inst)
                samples, dropped, _ = without_disturbed(samples)
            except CompassCalError as err:
                row["note"] = f"not scored: {data_relative(str(err))}"
                rows.append(row)
                continue
            # the whole flight's fits by the lag they are fitted at (None: refused); the one that measures the lag is
            # fitted at it
            whole_fits: dict[float, FlightFit | None] = {}
            try:
                fit = fit_any(samples, drop_disturbed=False, not_expressible=barred)
                lag_s, delta, n_fit, model = fit.lag_s, fit.huber_delta, fit.n_samples, model_name(
                    (fit.structure, fit.with_signal), isinstance(fit, StillFit))
                whole_fits[lag_s] = fit
            except CompassCalError as err:
                # refused on the whole flight: MAGFit and the onboard calibration are still scored (the verdict
                # asks whether MAGFit's best beats the onboard calibration), with no lag measured
                row["whole_refused"] = data_relative(str(err))
                b0 = samples.expected_body(0.0)
                mf0 = magfit_fits(samples.raw, b0, samples.signal, samples.units)[0]   # MAGFit's offsets fit
                lag_s, n_fit, model = 0.0, samples.raw.shape[0], "refused"
                delta = _huber_delta(np.linalg.norm(mf0.apply(samples.raw, samples.signal) - b0, axis=1))
            mg = convert_field(1.0, samples.units, "mgauss")
            onboard = log.mags[inst].onboard
            lags = {"firmware": fw_lag_s, "lag0": 0.0, "measured": lag_s}
            done: dict[float, dict] = {}
            for key in SCORINGS:
                L = lags[key]
                if L not in done:
                    if L not in whole_fits:   # the model compasscal chooses on the whole flight, fitted at this lag
                        try:
                            whole_fits[L] = fit_any(samples, drop_disturbed=False, lag_s=L, not_expressible=barred)
                        except CompassCalError:
                            whole_fits[L] = None
                    whole = whole_fits[L]
                    chosen, still = (None, False) if whole is None else ((whole.structure, whole.with_signal),
                                                                         isinstance(whole, StillFit))
                    # coverage weights of the field each table is scored against: they move with the lag, and one
                    # sample alone in its cell weighs up to n / occupied cells (dronekit compass 2: 70x the mean)
                    w, _ = coverage_weights(samples.expected_body(L))
                    # the headline is what the firmware applies: the model the default export writes; where it
                    # refuses the chosen one, the best model it writes is scored as compasscal, the other beside it
                    why = None if whole is None else export_refusal(whole, samples, log, inst)
                    alt = exportable_choice(samples, L, whole, log, inst) if why else None
                    unexportable, chosen = (chosen, alt) if alt else (None, chosen)
                    # a residual-mode compass whose every model the export refuses (the log lacks what composing
                    # with its onboard calibration needs: export.px4_compose) is scored as fitted: "fit only"
                    fit_only = samples.residual_mode and (whole is None or bool(why and not alt))
                    # compasscal's per-fold fits held to the export (a residual composed with the onboard
                    # calibration, as the firmware applies it), or on fit-only rows to the firmware's limits on the
                    # fit's values, as MAGFit's are
                    exported = ((lambda f, s, L=L: parameter_refusal(f, s, L, limits)) if fit_only
                                else (lambda f, s, log=log, inst=inst: export_refusal(f, s, log, inst)))
                    res = heldout(samples, L, onboard, chosen, unexportable, barred, limits, exported,
                                  px4_untakeable(log.mags[inst].onboard) if samples.residual_mode else frozenset(),
                                  residual_loss(samples, log, inst, whole),
                                  None if fit_only else (lambda s, f, L=L, log=log, inst=inst: exportable_choice(
                                      s, L, f, log, inst)))
                    done[L] = dict(measures(res, w, delta, mg), _models=res["models"], _mf_models=res["mf_models"],
                                   _chosen=chosen, _unexportable=unexportable, _export_refused=why,
                                   _still=still and not alt, _refused=res["r"].get("compasscal_refused"),
                                   _fit_only=fit_only)
                row[key] = done[L]
            # the fit ``run_flight`` makes: at the firmware's own delay for ArduPilot (the fit at that lag: the same
            # field, so the same parameters and prediction), at PX4's logged EKF2_MAG_DELAY where the flight does
            # not determine the lag (``lag.lag_determined``), else the one that measures the lag
            fw_fit = _firmware_lag_s(log)
            if fw_fit is None and "whole_refused" not in row and not fit.lag.get("determined", True):
                fw_fit = _undetermined_lag_s(log)
            at = lag_s if fw_fit is None else fw_fit
            if "whole_refused" not in row and at not in whole_fits:
                try:
                    whole_fits[at] = fit_any(samples, drop_disturbed=False, lag_s=at, not_expressible=barred)
                except CompassCalError:
                    whole_fits[at] = None
            row["product_refused"] = (None if "whole_refused" in row
                                      else product_refusal(whole_fits[at], inst, samples, log, at))
            row.update({"n": n_fit, "model": model, "barred": barred, "still": model.endswith("(still)"),
                        "refused": row["firmware"]["_refused"], "residual_mode": samples.residual_mode,
                        "fit_only": row["firmware"]["_fit_only"],
                        "dropped": dropped, "lag_ms": lag_s * 1e3, "fw_lag_ms": fw_lag_s * 1e3, "fw_why": fw_why,
                        "lag_cost_deg": lag_cost_deg(samples, lag_s - fw_lag_s)})
            rows.append(row)
    return rows


def export_refusal(fit, samples, log, instance: int) -> str | None:
    """Why ``compasscal export --format ardupilot`` (PX4 logs: ``px4``), with its default options, refuses the
    calibration ``compasscal flight`` writes from ``fit`` (``workflow.to_calibration``), or None: it exports."""
    cal = to_calibration(fit, samples, log, instance)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            export_text(cal, "px4" if log.format in ("ulog", "ulg") else "ardupilot")
    except CompassCalError as err:
        return f"{type(err).__name__}: {err}"
    return None


def parameter_refusal(fit, samples, lag_s: float, limits: AutopilotLimits) -> str | None:
    """The firmware's limits on a fit's own values (``export.form.autopilot_refusal``, the rule MAGFit's fits are
    held to, ``peers.magfit.firmware_valid``), for a compass whose every model the export refuses for a reason of the
    log (PX4 residual mode the export cannot compose), not of the fit; the field strength is the expected field's mean, as for MAGFit's."""
    strength = float(np.mean(np.linalg.norm(samples.expected_body(lag_s), axis=1)))
    return autopilot_refusal(fit.W, convert_field(fit.offset, fit.units, limits.unit),
                             float(convert_field(strength, fit.units, limits.unit)), limits)


def exportable_choice(samples, lag_s: float, whole, log, instance: int) -> tuple[str, bool] | None:
    """compasscal's own choice rule (``fit._choose``: the simplest determined model within SIMPLER_WITHIN of the
    best held-back plain residual) among the models of the whole flight's fit ``whole`` whose calibration the
    default export writes; None when it writes none (a refusal of the log, not of a model: e.g. residual mode whose
    log lacks what the composition needs)."""
    ok = []
    for sc in (x for x in getattr(whole, "scores", []) if x.determined):
        try:
            fit = fit_any(samples, structure=sc.structure, with_signal=sc.with_signal, drop_disturbed=False,
                          lag_s=lag_s)
        except CompassCalError:
            continue
        if export_refusal(fit, samples, log, instance) is None:
            ok.append(sc)
    if not ok:
        return None
    best = min(sc.heldout_plain for sc in ok)
    pick = next(sc for sc in ok if sc.heldout_plain <= best * (1 + SIMPLER_WITHIN))
    return pick.structure, pick.with_signal


def product_refusal(fit: FlightFit | None, instance: int, samples, log, lag_s: float) -> str | None:
    """Why ``compasscal flight`` with its defaults refuses this compass after fitting it (``fit``, as ``run_flight``
    fits it at ``lag_s``; None: refused at that lag), or None: the package's own rule (the mounting rotation the
    firmware cannot carry counted, ``workflow.count_rotation_left``, then ``workflow.check_heading_error`` at the
    default --max-heading-error), a refusal the verdict counts as one whatever the fold scores (a fit refused
    outright is ``whole_refused``)."""
    if fit is None:
        return None
    try:
        fit, left = count_rotation_left(fit, samples, log, instance, lambda sc: fit_any(
            samples, drop_disturbed=False, lag_s=lag_s, structure=sc.structure, with_signal=sc.with_signal))
        check_heading_error(fit, instance, MAX_HEADING_ERROR_DEG, left=left)
    except FlightRefused as err:
        parts = " + ".join(f"{k} {v:.2f}" for k, v in err.reason.get("prediction_parts_deg", {}).items())
        return (f"predicted heading error {err.reason['predicted_deg']:.3g} deg > {err.reason['limit_deg']:g} deg "
                "(the default --max-heading-error)" + (f"; its parts in quadrature (deg): {parts}" if parts else ""))
    return None


def speed() -> dict:
    log = simulated_log(simulate_flight(seed=7, duration_s=3600.0, rate_hz=100.0)[0])
    t0 = time.perf_counter()
    samples = prepare_samples(log, 0)
    t1 = time.perf_counter()
    fit = fit_flight(samples)
    t2 = time.perf_counter()
    return {"n": fit.n_samples, "prepare_s": t1 - t0, "fit_s": t2 - t1, "total_s": t2 - t0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 simulated seeds instead of 8")
    ap.add_argument("--logs-only", action="store_true", help="only the real logs (no simulation, no speed; "
                    "does not write the results file)")
    ap.add_argument("--log", action="append", metavar="NAME",
                    help="only this real log (repeatable; implies --logs-only)")
    ap.add_argument("--still-sweep", action="store_true",
                    help="only the simulated sweep behind the still-flight hand-over (MIN_DIRECTION_SPREAD_DEG)")
    args = ap.parse_args()
    if args.still_sweep:
        print("\n".join(still_sweep()))
        return 0
    args.logs_only = args.logs_only or bool(args.log)
    lines = ["# In-flight calibration benchmark (`benchmarks/bench_flight.py`)", ""]
    if not args.logs_only:
        lines += simulated_section(simulated(range(3 if args.quick else 8)))
    lines += real_section(real_logs(args.log))
    if args.logs_only:
        print("\n".join(lines))
        return 0
    lines += speed_section(speed())
    text = "\n".join(lines)
    print(text)
    (Path(__file__).resolve().parent / "results_flight.md").write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
