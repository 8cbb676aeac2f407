"""The in-flight fit: raw = D b + o + c s against the model field rotated into the body by the logged attitude.

Parametrisation. With W = D^-1, the calibrated field ``W (raw - o - c s)`` must equal the expected body field
``b = R_body_to_ned^T f_ned``. Written as ``W raw - k - q s = b`` (k = W o, q = W c) the model is *linear* in
(W, k, q), for every structure of W: identity (offsets), a I (scale), symmetric (iron, ArduPilot's DIA/ODI form) and
general (iron + rotation). The fit is iteratively reweighted least squares with a Huber weight on each sample's
3-D residual (robust to disturbed samples the segment filter, ``without_disturbed``, leaves in) times a weight
that equalises attitude coverage (80 cells of the expected-field direction on the sphere, each cell weighing the
same). The residual lives in field space, where the
dominant error -- the logged attitude's error rotating a 50 uT field -- is isotropic, so this is the maximum-
likelihood fit under Gaussian attitude noise. Residuals are correlated in time (the attitude error wanders), so the
covariance is inflated by the effective-sample-size factor from the residuals' lag-1 autocorrelation.

Model choice: every model, each with and without the interference term, is scored by its plain coverage-weighted
residual on held-back time blocks (5 contiguous blocks, each left out in turn, each fold weighted by the coverage
of its training blocks alone; MAGFit's measure); the simplest
model within 1 % of the best wins (``choice``; on a firmware that takes a rotation only as an orientation entry, the
rotation snapped to its nearest entry is a candidate of its own). The samples are prepared in ``samples``, the
coverage weights, the robust fit and the held-back scores are in ``scoring``, the uncertainty propagated in
``uncertainty``."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..quality import figures as quality
from ..core.arrays import median, row_norms
from ..core.errors import FitRefused, InputError
from ..geometry.quaternions import QuaternionRotations
# the model choice (``choice``; SIMPLER_WITHIN and ModelScore are also imported from here by the benchmarks)
from .choice import SIMPLER_WITHIN, ModelScore, calibrated, firmware_choice, score_models, snapped_candidates
from .choice import snapped_note, with_snapped
from .lag import LAG_GRID_S, estimate_lag, lag_summary, spread_rows, undetermined_note
from .orientation import FirmwareFrame, check_orientation, right_angle_costs
from .linear import STRUCTURES, features, moments, unpack
from .reference import YAW_KNOT_S, WanderUndetermined, YawProblem, fit_with_yaw
from .samples import FlightSamples, prepare_samples
# coverage_weights, huber_rms and _huber_delta are imported from here (the benchmarks)
from .scoring import N_BLOCKS, Problem, _huber_delta, coverage_weights, huber_rms  # noqa: F401
from .scoring import robust_fit, running_median_above, time_blocks, weighted_rms
from .uncertainty import JACKKNIFE_BLOCKS, block_jackknife, heading_error_deg, jackknife, parameter_covariance
from .uncertainty import lag_term, propagate

#: the offsets and the interference term are collinear when the signal barely varies about its mean: then
#: 1 - mean(s)^2 / mean(s^2) (the share of the signal's power that is variation) is below this
MIN_SIGNAL_VARIATION = 0.002
#: iron / rotation need the expected-field direction to span the sphere: smallest eigenvalue of its scatter
MIN_DIRECTION_EIGENVALUE = 1e-3
#: below this rms angle of the expected-field direction about its mean, the flight did not turn. Checked on the
#: tuning logs (2026-12-24, benchmarks/bench_flight.py's scoring, 5 / 7.5 / 10 / 15 / 20 deg): every table
#: identical, since their spreads are 37.1 (arduplane_sitl_vtol, both compasses), 32.8 (px4_esc_status) and 0.1
#: deg (px4_sitl_tagged_params, a still log): the tuning logs leave 0.1-32.8 deg open; 10 is not tuned by them
MIN_DIRECTION_SPREAD_DEG = 10.0
#: a segment whose 2-s running median residual (offsets + scale fit) exceeds this many times the flight's median
#: is disturbed (a crash, a magnet, an EKF reset) and left out of the fit and of the held-back score. Checked on
#: the tuning logs (2026-12-24, bench_flight's scoring, 3 / 4 / 5 / 6 / 8 / 10; only arduplane_sitl_vtol has
#: segments to leave out, from 8 up none): every value meets the benchmark's verdict on every tuning compass;
#: headline compasscal minus MAGFit (mGauss, compass 0 / 1) +0.06/+0.06, +0.01/0.00, -0.05/+0.12, +0.07/+0.07,
#: 0.00/-0.01, 0.00/-0.01, choice per fold +2.2/+2.8, +2.7/+2.7, +1.8/+0.5, +1.0/+1.0, 0.0/0.0, 0.0/0.0: flat
#: within 0.2 mGauss on the headline (the residuals themselves are of other samples at each value), the per-fold
#: choice closer to MAGFit from 6 up
DISTURBED_FACTOR = 5.0
DISTURBED_WINDOW_S = 2.0
LAG_MAX_POINTS = 50000         # the orientation check uses at most this many samples, evenly spread
#: the readings' median size over the expected field beyond which a unit error found at another right angle is
#: corroborated: a hard iron of 2 F makes |raw| up to 3 F; the unit errors named are 10x (counts) to 1000x (nT)
UNITS_RAW_FACTOR = 5.0
#: the units check's fit uses at most this many samples, evenly spread: it tells readings in nT from readings in
#: uT (a factor of 1000) by a fitted field strength that 50,000 samples give to ~1e-4
UNITS_MAX_POINTS = 50000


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


def _signal_variation(s: np.ndarray, w: np.ndarray) -> float:
    """1 - mean(s)^2 / mean(s^2), weighted: the share of the signal's power that is variation."""
    m1, m2 = np.average(s, weights=w), np.average(s ** 2, weights=w)
    return float(1 - m1 ** 2 / m2) if m2 > 0 else 0.0


def _determinacy(b: np.ndarray, s: np.ndarray | None, w: np.ndarray) -> dict[str, Any]:
    u = b / row_norms(b)[:, None]
    mean = np.average(u, axis=0, weights=w)
    centred = u - mean
    scatter = (centred * w[:, None]).T @ centred / np.sum(w)
    spread = float(np.degrees(np.sqrt(np.trace(scatter))))
    out = {"direction_spread_deg": spread, "direction_eigenvalues": np.linalg.eigvalsh(scatter).tolist()}
    if s is not None:
        out["signal_variation"] = _signal_variation(s, w)
        out["signal_range"] = (float(np.min(s)), float(np.max(s)))
    return out


def _signal_check(samples: FlightSamples, det: dict, with_signal: bool | None, notes: list[str]) -> bool:
    s = samples.signal
    if s is None:
        if with_signal:
            raise InputError("an interference term needs a current or throttle signal in the log")
        return False
    if det["signal_variation"] >= MIN_SIGNAL_VARIATION:
        return True
    lo, hi = det["signal_range"]
    unit = "A" if samples.signal_name == "current" else "(throttle 0-1)"
    msg = (f"the offsets and the {samples.signal_name} term are collinear: the {samples.signal_name} stayed at "
           f"{lo:.3g}-{hi:.3g} {unit} (its variation is {det['signal_variation']:.2%} of its power, "
           f"{MIN_SIGNAL_VARIATION:.1%} needed); fly with varying throttle (climbs, descents, fast forward legs) "
           "as well as slow yaw turns")
    if with_signal:
        raise FitRefused(msg)
    notes.append(msg + f"; fitted without the interference term, so the offsets hold its mean at this "
                 f"{samples.signal_name} only")
    return False


def without_disturbed(samples: FlightSamples, b: np.ndarray | None = None
                      ) -> tuple[FlightSamples, str, np.ndarray | None]:
    """The samples without disturbed segments (see DISTURBED_FACTOR; the residual of an offsets + scale fit, with
    the interference term where the signal determines it), and a note saying what was left out. ``b``: the
    expected body field at lag 0 when already computed."""
    b = samples.expected_body(0.0) if b is None else b
    n = b.shape[0]
    # with the interference term where the signal varies enough to be told from the offsets: without it the
    # flight's median residual holds the unmodelled current, which raises the threshold above a disturbance
    # (simulated 300-s flights, seeds 0-2, 20-40 uT per 40 A of current, a 15 uT magnet for 15 s: with the term
    # all of it left out and nothing else, without it none of it; tests/flight/test_disturbed_current.py). Judged
    # on dronekit_la_log171's crash (a judging log)
    s = samples.signal
    if s is not None and _signal_variation(s, np.ones(n)) < MIN_SIGNAL_VARIATION:
        s = None
    prob = Problem(features(samples.raw, s), b, np.ones(n), np.zeros(n, dtype=np.int64))
    _, Theta, _ = robust_fit(prob, "scale")
    r = prob.residual_norms(Theta)
    rate = (n - 1) / max(samples.t_s[-1] - samples.t_s[0], 1e-9)
    bad = running_median_above(r, max(3, int(rate * DISTURBED_WINDOW_S) | 1), DISTURBED_FACTOR * median(r))
    if not np.any(bad) or np.mean(bad) > 0.5:
        return samples, "", None
    keep = ~bad
    t_bad = samples.t_s[bad]
    edges = np.flatnonzero(np.diff(bad.astype(np.int8)) != 0)
    note = (f"{np.count_nonzero(bad)} samples ({np.mean(bad):.1%}, {t_bad[0]:.1f}-{t_bad[-1]:.1f} s, "
            f"{(edges.size + 1) // 2 or 1} segment(s)) left out as disturbed: their residual exceeded "
            f"{DISTURBED_FACTOR:g} times the flight's median for {DISTURBED_WINDOW_S:g} s or more")
    return replace(samples, t_s=samples.t_s[keep], raw=samples.raw[keep], field_ned=samples.field_ned[keep],
                   signal=None if samples.signal is None else samples.signal[keep]), note, keep


#: --lag beyond this (s) is not a magnetometer's lag but a mistake (the estimate searches +-0.2 s)
MAX_GIVEN_LAG_S = 1.0


@dataclass
class _Start:
    """What the checks before the fit established."""

    samples: FlightSamples
    notes: list[str]
    b0: np.ndarray               # expected body field at lag 0
    w0: np.ndarray               # coverage weights at lag 0
    det: dict[str, Any]
    signal_ok: bool
    iron_ok: bool
    coverage: float = np.nan     # share of coverage cells occupied at lag 0


def check_options(structure: str, lag_s: float | None) -> None:
    """The fit's options as given (InputError): a known model, a --lag that is a lag."""
    if structure != "auto" and structure not in STRUCTURES:
        raise InputError(f"unknown model {structure!r}; use auto or one of {', '.join(STRUCTURES)}")
    if lag_s is not None and not (np.isfinite(lag_s) and abs(lag_s) <= MAX_GIVEN_LAG_S):
        raise InputError(f"--lag must be a finite number of seconds within +-{MAX_GIVEN_LAG_S:g}, not {lag_s}")


def _check_units(samples: FlightSamples) -> None:
    """The field-strength plausibility check ``calibrate`` applies (quality.judge_matrix), on an offsets + scale
    fit of at most UNITS_MAX_POINTS samples: readings in nT labelled uT fit a scale of 0.001 and a field of
    ~50,000 "uT" (issue 22). The fit is in the right-angle axes it fits best (``right_angle_costs``), which a unit
    error does not change: in the log's own axes a magnetometer mounted at a right angle to the body fits a scale
    near cos 90 deg (simulated YAW_90: a "948 uT" field, refused as "likely --units counts";
    tests/flight/test_units_mounting.py), and the orientation check (offsets only) cannot tell the mounting of
    readings in other units. A general matrix, whose determinant no mounting changes, is not used: on
    dronekit_la_log171 compass 2 (a judging log) its extra freedom fitted a 104 uT field."""
    rows = spread_rows(samples.t_s.size, UNITS_MAX_POINTS)
    b = samples.expected_body(0.0, rows)
    n = b.shape[0]
    # the best right angle whose scale is positive: a magnetometer between right angles (45 deg) can fit its best
    # right angle with a negative scale (a mirror), which judge_matrix calls "non-positive determinant" and the unit
    # check would miss (review: YAW_45 readings x1000 on arduplane_423 passed); where none is positive the readings
    # do not follow the attitude at all and the fit's own checks refuse them
    W = o = None
    field_strength = median(row_norms(b))
    for _, _, R in right_angle_costs(features(raw := samples.raw[rows], None), b, np.ones(n), "scale"):
        prob = Problem(features(raw @ R.T, None), b, np.ones(n), np.zeros(n, dtype=np.int64))
        theta, _, _ = robust_fit(prob, "scale")
        if theta[0] > 0:
            W, o, _ = unpack(theta, "scale", False)
            break
    if W is None or o is None:
        return
    if not np.allclose(R, np.eye(3)):
        # a right angle other than the logged axes is the mounting's business: a unit error also shows in the
        # readings' own size, whatever the attitude (readings that do not follow the attitude at all fit any
        # rotation with a meaningless scale: a simulated log tumbling under a yaw-only ATTITUDE was hinted nT)
        size = median(row_norms(raw)) / field_strength
        if 1.0 / UNITS_RAW_FACTOR < size < UNITS_RAW_FACTOR:
            return
    problems, _ = quality.judge_matrix(o, W, field_strength, samples.units, max_condition=np.inf)
    bad = [p for p in problems if p.startswith("implausible field")]
    if bad:
        raise InputError(f"the magnetometer readings do not fit the field model in {samples.units}: {bad[0]} "
                         "(flight --units)")


class StillFlight(FitRefused):
    """``_start``'s refusal of a flight that barely turned, with what its checks established (``start``):
    ``still.fit_still`` fits what such a flight determines."""

    def __init__(self, message: str, start: _Start) -> None:
        super().__init__(message)
        self.start = start


def _start(samples: FlightSamples, with_signal: bool | None, drop_disturbed: bool) -> _Start:
    """The checks before the fit: disturbed segments, whether the flight turned, units, the signal and iron terms'
    determinacy."""
    notes = list(samples.notes)
    b0 = samples.expected_body(0.0)
    if drop_disturbed:
        samples, dropped, keep = without_disturbed(samples, b0)
        if keep is not None:
            notes.append(dropped)
            b0 = b0[keep]
    w0, coverage0 = coverage_weights(b0)
    det = _determinacy(b0, samples.signal, w0)
    if det["direction_spread_deg"] < MIN_DIRECTION_SPREAD_DEG:   # what such a flight determines: flight/still.py
        raise StillFlight(f"the vehicle barely turned (the field direction in the body varied by "
                          f"{det['direction_spread_deg']:.1f} deg rms, {MIN_DIRECTION_SPREAD_DEG:g} needed): the "
                          "offsets cannot be told from an error of the logged attitude; fly a few slow 360 deg yaw "
                          "turns and some banked turns", _Start(samples, notes, b0, w0, det, False, False, coverage0))
    _check_units(samples)   # after the turn check: without turns the scale is undetermined
    signal_ok = _signal_check(samples, det, with_signal, notes)
    iron_ok = det["direction_eigenvalues"][0] >= MIN_DIRECTION_EIGENVALUE
    return _Start(samples, notes, b0, w0, det, signal_ok, iron_ok, coverage0)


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
    leave out disturbed segments first (``without_disturbed``). ``firmware_lag_s``: the firmware's own fixed delay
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
