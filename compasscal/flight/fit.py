"""The in-flight fit: raw = D b + o + c s against the model field rotated into the body by the logged attitude.

Parametrisation. With W = D^-1, the calibrated field ``W (raw - o - c s)`` must equal the expected body field
``b = R_body_to_ned^T f_ned``. Written as ``W raw - k - q s = b`` (k = W o, q = W c) the model is *linear* in
(W, k, q), for every structure of W: identity (offsets), a I (scale), symmetric (iron, ArduPilot's DIA/ODI form) and
general (iron + rotation). The fit is iteratively reweighted least squares with a Huber weight on each sample's
3-D residual (robust to disturbed samples the segment filter, ``checks.without_disturbed``, leaves in) times a weight
that equalises attitude coverage (80 cells of the expected-field direction on the sphere, each cell weighing the
same). The residual lives in field space, where the
dominant error -- the logged attitude's error rotating a 50 uT field -- is isotropic, so this is the maximum-
likelihood fit under Gaussian attitude noise. Residuals are correlated in time (the attitude error wanders), so the
covariance is inflated by the effective-sample-size factor from the residuals' lag-1 autocorrelation.

Model choice: every model, each with and without the interference term, is scored by its plain coverage-weighted
residual on held-back time blocks (5 contiguous blocks, each left out in turn, each fold weighted by the coverage
of its training blocks alone; MAGFit's measure); the simplest
model within 1 % of the best wins (``choice``; on a firmware that takes a rotation only as an orientation entry, the
rotation snapped to its nearest entry is a candidate of its own). The samples are prepared in ``samples``, checked
in ``checks`` (disturbed segments, turns, units, what the signal and the attitudes determine), the coverage weights, the robust fit and the held-back scores are in ``scoring``, the uncertainty propagated in
``uncertainty``."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..core.arrays import median, row_norms
from ..geometry.quaternions import QuaternionRotations
# the model choice (``choice``; SIMPLER_WITHIN and ModelScore are also imported from here by the benchmarks)
from .choice import SIMPLER_WITHIN, ModelScore, calibrated, firmware_choice, score_models, snapped_candidates
from .choice import snapped_note, with_snapped
from .checks import _Start, _start, check_options
from .lag import estimate_lag, lag_summary, spread_rows, undetermined_note
from .orientation import FirmwareFrame, check_orientation
from .linear import STRUCTURES, features, moments, unpack
from .reference import YAW_KNOT_S, WanderUndetermined, YawProblem, fit_with_yaw
from .samples import FlightSamples, prepare_samples  # noqa: F401  (re-exported: flight, the tests)
# coverage_weights, huber_rms and _huber_delta are imported from here (the benchmarks)
from .scoring import N_BLOCKS, Problem, _huber_delta, coverage_weights, huber_rms  # noqa: F401
from .scoring import time_blocks, weighted_rms
from .uncertainty import JACKKNIFE_BLOCKS, block_jackknife, heading_error_deg, jackknife, parameter_covariance
from .uncertainty import lag_term, propagate

LAG_MAX_POINTS = 50000         # the orientation check uses at most this many samples, evenly spread


# ------------------------------------------------------------------------------------------ the fit
@dataclass
class FlightFit:
    """The chosen calibration W (raw - o - c s) and the evidence."""

    structure: str
    with_signal: bool
    signal_name: str | None
    W: np.ndarray
    offset: np.ndarray
    coefficients: np.ndarray      # c, units per A or per unit throttle (raw frame)
    units: str
    lag_s: float
    orientation: dict[str, Any]
    scores: list[ModelScore]
    covariance: np.ndarray        # 12x12 of (offset, W row-major)
    coefficient_std: np.ndarray
    residual_rms: float           # in-sample, coverage-weighted
    heldout_rms: float
    predicted_heading_error_deg: float
    coverage: float
    direction_spread_deg: float
    field_strength: float
    rotation_deg: float           # angle of W's rotation part
    n_samples: int
    huber_delta: float            # the Huber threshold of the held-back measure, samples' units
    heldout_plain: float          # plain coverage-weighted held-back RMS (MAGFit's measure)
    notes: list[str] = field(default_factory=list)
    lag: dict[str, Any] = field(default_factory=dict)
    reference_yaw: dict[str, Any] = field(default_factory=dict)   # the fitted wander of the logged yaw
    #: the predicted heading error's parts (deg; their squares add to its square): "formula" (the white-noise
    #: covariance widened for the residuals' correlation), "jackknife" (over time blocks), "lag" where counted
    prediction_parts: dict[str, float] = field(default_factory=dict)

    @property
    def fitted_lag_s(self) -> float:   # the lag of the field the parameters were fitted against
        return float(self.lag.get("fitted_at_s", self.lag_s))

    def apply(self, raw: np.ndarray, s: np.ndarray | None = None) -> np.ndarray:
        x = raw - self.offset
        if s is not None and self.with_signal:
            x = x - s[:, None] * self.coefficients
        return x @ self.W.T


def _orientation(st: _Start, s: np.ndarray | None, base: FirmwareFrame | None = None) -> dict[str, Any]:
    """MAGFit's right-angle orientation check on at most LAG_MAX_POINTS samples, with its note; from the axes of
    ``base`` (the rotation the firmware applies itself, ``FirmwareFrame``) where given: R0 = R base."""
    b0, w0 = st.b0, st.w0
    sub = spread_rows(b0.shape[0], LAG_MAX_POINTS)
    raw = st.samples.raw[sub] if base is None else st.samples.raw[sub] @ base.frame.T
    info = check_orientation(raw, b0[sub], None if s is None else s[sub], w0[sub])
    if info["changed"]:
        st.notes.append(f"the magnetometer axes fit a right-angle rotation (ZYX {info['euler_zyx_deg']} deg) "
                        f"{info['cost_ratio_vs_identity']:.1f} times better than as logged"
                        + (f" in the axes of {base.label}" if base is not None else "")
                        + ": check COMPASS_ORIENT / CAL_MAGn_ROT")
    if base is not None:
        R0 = info["R0"] @ base.frame
        st.notes.append(f"fitted in the axes of {base.label}, which the firmware applies itself ({base})")
        info = {**info, "R0": R0, "changed": not np.allclose(R0, np.eye(3)), "frame": base.label,
                "euler_zyx_deg": QuaternionRotations.from_matrix(R0).as_euler("ZYX", degrees=True).round(6).tolist()}
    return info


def wander_kept(with_wander: float, without: float) -> bool:
    """Whether the yaw-wander nuisance is kept: the model choice's own rule for a more complex model
    (``choice.choose``), its held-back plain residual ``with_wander`` lower than the fit's ``without`` by more than
    SIMPLER_WITHIN.

    Set on the tuning logs (benchmarks/bench_flight.py, all three scorings): the rule it replaces kept the wander
    unless it was more than SIMPLER_WITHIN worse, so gains within the noise kept it. On arduplane_sitl_vtol
    compass 0 at the firmware's 60 ms the benchmark's held-back residual goes 17.9 -> 17.0 mGauss (choice per fold
    19.7 -> 18.9), px4_esc_status 18.6 -> 18.4 (60 ms and no lag), no tuning compass worse in any table. On the
    simulated flights, whose logged yaw wanders by ~1 deg, the wander lowers the held-back residual by 1.1-11.7 %
    (seeds 0-15): it is kept on every one (tests/flight/test_fit_simulated.py). Its held-back blocks are scored
    with the mean yaw error its training blocks found (``fit_with_yaw``: seeds 10 and 14 lost 0.70 / 0.71 deg of
    heading to the fit without it, which takes that mean in as a rotation). The rule before that, always kept,
    left px4_esc_status (a tuning log, lag 0) at 23.7 mGauss against MAGFit's 19.6."""
    return with_wander * (1 + SIMPLER_WITHIN) < without


def _with_yaw_nuisance(samples: FlightSamples, fit_at: float, chosen: ModelScore, prob: Problem, b: np.ndarray,
                       w_cov: np.ndarray, wr: np.ndarray, theta: np.ndarray, delta: float, blocks: np.ndarray):
    """The chosen model refitted with the logged yaw's wander as a nuisance (``reference.fit_with_yaw``), its
    held-back blocks scored against the reference as logged turned by the mean yaw error the other blocks found
    (``fit_flight`` keeps it only where that beats the fit without it, ``wander_kept``). Returns (theta, weights,
    residual, jackknife, held-back Huber RMS, held-back plain RMS, yaw figures)."""
    f = samples.field_ned
    u_ned = np.column_stack([-f[:, 1], f[:, 0], np.zeros(f.shape[0])])
    u = samples.to_body(u_ned, fit_at)
    n = prob.phi.shape[0]
    jblocks = np.minimum((np.arange(n) * JACKKNIFE_BLOCKS) // n, JACKKNIFE_BLOCKS - 1)
    yp = YawProblem(prob.phi, b, u, samples.t_s, chosen.structure, jblocks, JACKKNIFE_BLOCKS)
    th_y, beta, wr_y, res_y, r_held, left_out = fit_with_yaw(yp, w_cov, wr, theta, delta, blocks, N_BLOCKS)
    # leverage-corrected like the fit without the wander's (the blocks' moments at the final weights)
    G, _, _, _ = moments(prob.phi, b, wr_y, jblocks, JACKKNIFE_BLOCKS)
    jack_y = block_jackknife(left_out, th_y, G, yp.T)
    held_y = huber_rms(r_held, w_cov, delta)
    info = {"knot_s": YAW_KNOT_S, "rms_deg": float(np.degrees(np.sqrt(np.mean(beta ** 2)))),
            "mean_deg": float(np.degrees(np.mean(beta))), "heldout_with": held_y,
            "heldout_without": chosen.heldout_rms}
    plain = float(np.sqrt(np.sum(w_cov * r_held ** 2) / np.sum(w_cov)))
    info.update(heldout_plain_with=plain, heldout_plain_without=chosen.heldout_pooled)
    return th_y, wr_y, res_y, jack_y, held_y, plain, info


def _final(samples: FlightSamples, fit_at: float, chosen: ModelScore, fitted: tuple, b: np.ndarray,
           w_cov: np.ndarray, delta: float, blocks: np.ndarray, yaw_nuisance: bool) -> tuple:
    """The model ``chosen`` (``fitted``: its problem, theta, Theta, robust weights) with the yaw wander where it is
    kept (``_with_yaw_nuisance``, ``wander_kept``): (theta, weights, residual or None, jackknife or None, held-back
    Huber RMS, held-back plain RMS, yaw figures, notes)."""
    prob, theta, _, wr = fitted
    notes: list[str] = []
    try:
        yawed = _with_yaw_nuisance(samples, fit_at, chosen, prob, b, w_cov, wr, theta, delta, blocks) \
            if yaw_nuisance else None
    except WanderUndetermined as err:   # a nuisance it cannot determine is not modelled: the fit without it
        notes.append(f"the logged yaw's wander is not modelled: {str(err).split('; leave the gap')[0]}")
        return theta, wr, None, None, chosen.heldout_rms, chosen.heldout_plain, {"used": False}, notes
    if yawed is None:
        return theta, wr, None, None, chosen.heldout_rms, chosen.heldout_plain, {}, notes
    if wander_kept(yawed[5], chosen.heldout_pooled):   # both trained with the whole flight's weights
        return (*yawed, notes)
    yawed[-1]["used"] = False
    notes.append(f"the logged yaw's wander is not modelled: with it the held-back residual is "
                 f"{yawed[5] / chosen.heldout_pooled - 1:+.1%}, not lower by more than {SIMPLER_WITHIN:.0%}")
    return theta, wr, None, None, chosen.heldout_rms, chosen.heldout_plain, yawed[-1], notes


def _snap_drop_deg(samples: FlightSamples, fit_at: float, chosen: ModelScore, final: tuple,
                   frames: tuple[np.ndarray, np.ndarray], scores: list[ModelScore], fits: dict, *args: Any) -> float:
    """What the snapped rotation ``chosen`` (``final``, fitted in the entry's axes ``frames[0]``) drops (its
    ``snap_drop_deg``, set): the RMS over the flight of the heading difference, through the logged attitude at
    ``fit_at``, from the free rotation model (fitted in the axes ``frames[1]``, finished as ``_final`` finishes
    the chosen one: ``args``), the measure ``workflow.rotation_left`` counts of the rotation a written calibration
    leaves."""
    free = next(sc for sc in sorted(scores, key=lambda sc: sc.with_signal != chosen.with_signal)
                if sc.structure == "rotation" and sc.determined)
    free_final = _final(samples, fit_at, free, fits[(free.structure, free.with_signal)], *args)
    heading = [np.degrees(np.arctan2(*samples.to_ned(calibrated(samples, frame, f[0], sc.structure, sig), fit_at)
                                     [:, 1::-1].T))
               for frame, f, sc, sig in ((frames[0], final, chosen, samples.signal if chosen.with_signal else None),
                                         (frames[1], free_final, free, samples.signal if free.with_signal else None))]
    d = (heading[0] - heading[1] + 180) % 360 - 180
    chosen.snap_drop_deg = float(np.sqrt(np.mean(d ** 2)))
    return chosen.snap_drop_deg


def fit_flight(samples: FlightSamples, *, structure: str = "auto", with_signal: bool | None = None,
               lag_s: float | None = None, drop_disturbed: bool = True, yaw_nuisance: bool = True,
               firmware_lag_s: float | None = None, undetermined_lag_s: float | None = None,
               not_expressible: Mapping[str, str] | None = None) -> FlightFit:
    """Fit compass samples. ``structure``: one of STRUCTURES or "auto" (held-back choice); ``with_signal``: None
    chooses on held-back blocks, True requires the interference term (refused when the flight does not determine
    it), False leaves it out. ``lag_s``: the magnetometer-to-attitude lag, None estimates it. ``drop_disturbed``:
    leave out disturbed segments first (``checks.without_disturbed``). ``firmware_lag_s``: the firmware's own fixed delay
    (ArduPilot's EKF, ``lag.firmware_mag_delay_s``): the fit is against the field at it, what the firmware compares
    the parameters with; the lag is still measured (``lag_s``; ``fitted_lag_s``: the one fitted at).
    ``undetermined_lag_s``: the delay to fit at instead of the measured lag where the flight does not determine it
    (``lag.lag_determined``; PX4: the logged EKF2_MAG_DELAY, which its export then keeps). ``not_expressible``:
    structure -> why the log's firmware cannot take its parameters (``core.firmware.rotation_fate``, which export
    applies): with ``structure`` "auto" such a model is scored but not chosen (``choice.firmware_choice``); where the
    firmware takes a rotation only as its nearest orientation entry (an ``orientation.EnumOnly`` reason), the
    rotation snapped to that entry is scored as written (its symmetric part fitted in the entry's axes,
    ``choice.snapped_candidates``) and is a candidate where the snap drops no more than the reason's limit
    (``_snap_drop_deg``, after the fit: else chosen again without it).

    Steps: check the options and units, leave out disturbed segments, check what the flight determines
    (``_start``); the orientation check; the lag; every model's held-back score (``choice.score_models``) and the
    choice (``choice.firmware_choice``); the chosen model with the yaw wander (``_with_yaw_nuisance``); its
    covariance."""
    check_options(structure, lag_s)
    st = _start(samples, with_signal, drop_disturbed)
    samples, notes = st.samples, st.notes
    s = samples.signal if st.signal_ok else None
    base = (not_expressible or {}).get("rotation")
    R0_info = _orientation(st, s, base if isinstance(base, FirmwareFrame) else None)
    R0 = R0_info["R0"]
    raw = samples.raw @ R0.T
    phi_full = features(raw, s)
    if lag_s is None:
        lag = estimate_lag(samples, phi_full, st.b0, st.w0, "rotation" if st.iron_ok else "offsets")
    else:
        lag = {"lag_s": float(lag_s), "estimated": False, "given": True}
    if lag.get("at_grid_edge_s"):
        notes.append("the lag search's minimum lies on its edge (" + ", ".join(
            f"{k} {v * 1e3:+.0f} ms" for k, v in lag["at_grid_edge_s"].items()) + "): not a resolved lag"
            + ("" if lag["estimated"] else ", fitted at 0; pass --lag if the magnetometer's lag is known"))
    undetermined = undetermined_note(lag)
    if undetermined:
        notes.append(undetermined)
    if firmware_lag_s is None and undetermined and undetermined_lag_s is not None:
        firmware_lag_s = undetermined_lag_s     # the firmware keeps its own delay: fitted at it
    fit_at = lag["lag_s"] if firmware_lag_s is None else float(firmware_lag_s)
    if firmware_lag_s is not None:
        lag["fitted_at_s"] = fit_at
        notes.append(f"fitted against the attitude {fit_at * 1e3:.0f} ms before each reading, the delay the firmware "
                     f"applies when it fuses the compass (the lag measured: {lag_summary(lag)})")
    # the attitude at fit_at as quaternions (slerped once, kept by the samples), not a scipy Rotation (issue 23)
    b = samples.expected_body(fit_at) if fit_at else st.b0
    w_cov, coverage = coverage_weights(b) if fit_at else (st.w0, st.coverage)
    blocks = time_blocks(raw.shape[0])
    sig_options = ([False, True] if st.signal_ok else [False]) if with_signal is None else [bool(with_signal)]
    scores, fits, wr_all, delta = score_models(phi_full, b, w_cov, blocks, structure, sig_options, st.iron_ok)
    if structure != "auto" and not_expressible and structure in not_expressible:
        notes.append(f"--model {structure}: the firmware cannot take its parameters ({not_expressible[structure]}): "
                     "export will refuse it or drop that part")
    # a rotation the firmware takes only as its nearest orientation entry: a candidate as that entry (``choice``)
    snap = getattr((not_expressible or {}).get("rotation"), "snap", None) if structure == "auto" else None
    extra, snap_fits, E, E_info = (snapped_candidates(snap, samples, s, R0, (scores, fits), (wr_all, delta),
                                                      (b, w_cov, blocks, sig_options)) if snap else ([], {}, R0, {}))
    scores, limit = with_snapped(scores, extra), np.inf if snap is None else snap.limit_deg
    for _ in range(2):   # a snapped rotation that drops more than the limit (``_snap_drop_deg``) is chosen again
        choice_notes: list[str] = []
        chosen = firmware_choice(scores, not_expressible if structure == "auto" else None, samples.units,
                                 choice_notes)
        final = _final(samples, fit_at, chosen, (snap_fits if chosen.enum else fits)[(chosen.structure,
                       chosen.with_signal)], b, w_cov, delta, blocks, yaw_nuisance)
        if not chosen.enum or _snap_drop_deg(samples, fit_at, chosen, final, (E, R0), scores, fits, b, w_cov, delta,
                                             blocks, yaw_nuisance) <= limit:
            break
        for sc in extra:
            sc.firmware = (f"snapped to the nearest orientation {sc.enum}, the fitted rotation drops "
                           f"{chosen.snap_drop_deg:.2f} deg RMS of heading over the flight, more than the "
                           f"{limit:g} deg limit")
    notes += choice_notes + final[-1]
    if chosen.enum:   # fitted in the entry's axes, which replace the orientation check's
        fits, R0, R0_info = snap_fits, E, E_info
        notes.append(snapped_note(chosen, samples.units))
    prob, _, Theta, _ = fits[(chosen.structure, chosen.with_signal)]
    theta, wr, res, jack, heldout, heldout_plain, yaw_info, _ = final
    res = prob.phi @ Theta - b if res is None else res
    W1, o1, c1 = unpack(theta, chosen.structure, chosen.with_signal)
    W, o, c = W1 @ R0, R0.T @ o1, R0.T @ c1
    jack = jackknife(prob, chosen.structure, wr) if jack is None else jack
    cov_theta = parameter_covariance(prob.phi, b, theta, chosen.structure, wr, res, jack)
    parts = {"formula": cov_theta - jack, "jackknife": jack}
    # the lag's error, which the wander's knots take up where it is kept (``uncertainty.lag_covariance``)
    wander = yaw_nuisance and yaw_info.get("used", True)
    if not wander and not lag.get("given") and fit_at == lag["lag_s"]:
        parts["lag"] = lag_term(samples, prob.phi, fit_at, chosen.structure, wr, lag)
        cov_theta = cov_theta + parts["lag"]
    cov12, c_std = propagate(theta, cov_theta, chosen.structure, chosen.with_signal, R0)
    heading = heading_error_deg(cov_theta, chosen.structure, chosen.with_signal, b, s, W1, o1, c1)
    split = {k: heading_error_deg(np.broadcast_to(v, cov_theta.shape), chosen.structure, chosen.with_signal, b, s,
                                  W1, o1, c1) for k, v in parts.items()}
    U, _, Vt = np.linalg.svd(W)
    rot_deg = float(np.degrees(QuaternionRotations.from_matrix(U @ Vt).magnitude()))
    return FlightFit(chosen.structure, chosen.with_signal, samples.signal_name if chosen.with_signal else None,
                     W, o, c, samples.units, float(lag["lag_s"]), R0_info, scores, cov12, c_std,
                     weighted_rms(res, w_cov), heldout, heading, coverage, st.det["direction_spread_deg"],
                     median(row_norms(b)), rot_deg, int(raw.shape[0]), float(delta),
                     heldout_plain, notes, lag, yaw_info, split)
