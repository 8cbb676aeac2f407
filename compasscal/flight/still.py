"""A flight that barely turned: the offsets (and the current / throttle term) it determines, honestly labelled.

When the field direction in the body varies by less than ``checks.MIN_DIRECTION_SPREAD_DEG`` (a hover, a bench log, a
vehicle on the ground), no scale, iron or rotation is determined, and the offsets cannot be told from an error of
the expected field: whatever the model field or the logged attitude gets wrong at the one attitude flown, the
offsets absorb. What such a log *can* determine is the offsets against the model field at the logged attitude,
and the interference term where its signal varies (``fit``'s signal determinacy check). ``fit_still`` fits them
(the same robust weighted least squares, coverage weights and held-back time blocks as ``fit.fit_flight``) and
states two things apart:

* the *predicted* part, from the recording: the parameter covariance (white-noise formula widened for correlated
  residuals, plus the block jackknife, ``uncertainty``) propagated to the heading error in level flight. This is
  what --max-heading-error judges, as ``calibrate`` judges its predicted part (``pipeline.prediction``: an assumed
  term is stated, never counted and never judged);
* the *assumed* terms, with their size and how to measure them, never counted as predicted (``assumed_terms``):
  the field model's error, an assumed date's secular variation, and the logged attitude's tilt and yaw error.
  Each moves the offsets by the body-frame vector it puts between the expected and the true field, ~|B| sin(err)
  for an attitude error; when the vehicle later turns, that fixed body vector costs up to |delta_b_h| / H of heading
  (its horizontal part over the horizontal field).

``fit_any`` is the entry point ``run_flight`` and the benchmark use: ``fit.fit_flight``, and this path where its
turn check raises ``checks.StillFlight``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.arrays import median, row_norms
from ..core.errors import FitRefused, InputError
from ..core.units import convert_field
from ..geomag import automatic_model, decimal_year, error_model_basis
from ..geomag import field as geomag_field
from .choice import ModelScore, choose
from .checks import MIN_DIRECTION_SPREAD_DEG, StillFlight, _signal_check, _Start
from .fit import FlightFit, fit_flight
from .linear import STRUCTURES, features, unpack
from .reference import YAW_PRIOR_DEG
from .samples import FlightSamples
from .scoring import time_blocks
from .scoring import Problem, _huber_delta, coverage_weights, heldout_scores, robust_fit, weighted_rms
from .uncertainty import heading_error_deg, jackknife, parameter_covariance, propagate

#: what a still fit is, in every place a user reads it (summary, JSON verdict and notes, report, refusal page)
STILL_VERDICT = "offsets from the model field at one attitude, not checked by rotation: fly turns to verify"

#: the field model's published uncertainty, nT (1-sigma global averages of the error model, north X / east Y /
#: down Z): WMM2025 Technical Report (Chulliat et al., NOAA NCEI / BGS, December 2024), error model table:
#: X 137, Y 89, Z 141 nT (H 133, F 138 nT, I 0.20 deg, D 0.26 deg). It is dominated by the crustal field, which
#: no degree-12/13 model holds; IGRF-14 publishes no error model, and the same values stand for it (as
#: ``geomag.model``'s declination uncertainty does), a lower bound for past epochs.
FIELD_MODEL_ERROR_NT = (137.0, 89.0, 141.0)
#: the same error model's total intensity F, nT: a gap between the readings' strength and the model's beyond 3x it
#: is named (the offsets take it up, whatever its cause)
FIELD_MODEL_ERROR_F_NT = 138.0
#: a still fit of readings with the onboard calibration applied (residual mode) is refused where its residual
#: offsets exceed this share of the field, or the readings' strength differs from the model's by more than 3x the
#: model's F error plus this share: the onboard calibration removed the hard iron, and its scale is the sensor's own
#: gain (PX4 leaves the sphere's radius as fitted) or the field's at calibration (ArduPilot's COMPASS_SCALE), within
#: a fifth of the field (an assumption, stated as one; no source gives a figure); a wrong site for the field model
#: puts up to twice the field there (the field's strength is 250-650 mGauss over the Earth, its dip -90..90 deg).
#: Raw readings hold the real hard iron, which the firmware accepts up to COMPASS_OFFS_MAX / MAG_MAX_OFFSET_LEN
#: (export.form): their strength gap, never larger than the offsets, tells nothing more, so they are not judged here
RESIDUAL_SHARE_MAX = 0.2
#: the assumed date's error (years) the secular-variation term is stated for: the project's own tolerance for a
#: --date that disagrees with the log (``samples.MAX_DATE_DISAGREEMENT_YR``)
DATE_ERROR_YR = 1.0
#: 1-sigma mean error (deg) of the logged roll and pitch, per axis: a vehicle that does not move levels its EKF on
#: the accelerometer, whose horizontal bias is not observable then (PX4-ECL PR #818 stops learning it before
#: takeoff for that reason), so the accelerometer's residual bias after calibration and the board's mounting tilt
#: are the tilt error: 0.09 m/s^2 is 0.5 deg. An assumption (no source gives a typical figure), stated as one, with
#: how to measure it; the logged yaw's is ``reference.YAW_PRIOR_DEG``.
TILT_ERROR_DEG = 0.5
#: the readings' median strength over the model field's beyond which the units are wrong, not the offsets: hard
#: iron beyond 3x the field is implausible (MAGFit's offsets limit, 1500 mGauss, is 3x a 500 mGauss field), a unit
#: mistake is 10x-1000x
MAX_STRENGTH_RATIO = 4.0
#: what a still fit leaves undetermined, neither predicted nor assumed: stated with it. Simulated hovers (4 seeds,
#: 1-15 deg of wobble, 6 % soft iron, 3 deg mount, the flight simulation's attitude errors) leave 2.4-2.7 deg rms of
#: heading once turning, against 0.77-0.96 deg without them (benchmarks/bench_flight.py --still-sweep); the still
#: fit and the full fit agree within 0.05 deg from 6 to 17 deg of direction spread, so the hand-over at
#: MIN_DIRECTION_SPREAD_DEG (10 deg) costs nothing, and the full fit pulls ahead only from ~20 deg (1.3 vs 2.7 deg
#: with the distortions)
NOT_DETERMINED = ("the scale, soft iron and mounting rotation are not determined by a flight that did not turn: they "
                  "stay as the onboard calibration had them (residual mode) or at identity (the export writes them as "
                  "for any offsets-only flight fit); their error is neither predicted nor among the assumed terms "
                  "(a few % of soft iron costs degrees once the vehicle turns)")
#: the rows of an offsets fit's parameter vector: 3 offsets (+ 3 interference coefficients) and 5 residual degrees
#: of freedom, the sample minimum ``calibrate`` applies (parameters + 5)
MIN_RESIDUAL_DOF = 5


@dataclass
class StillFit(FlightFit):
    """A ``FlightFit`` of offsets (W = I) from a flight that barely turned, with the assumed terms apart."""

    assumed: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------------ assumed terms
def _term(name: str, cov_body: np.ndarray, horizontal: float, units: str, how: str, **extra: Any) -> dict[str, Any]:
    """One assumed term: the offsets' error it causes (rms of the body vector) and the heading error its horizontal
    part costs when the vehicle later turns, level (|delta_b_h| / H)."""
    cov_body = np.asarray(cov_body, dtype=np.float64)
    size = float(np.sqrt(max(np.trace(cov_body), 0.0)))
    size_h = float(np.sqrt(max(cov_body[0, 0] + cov_body[1, 1], 0.0)))
    return {"term": name, "offset_error": size, "offset_error_mgauss": float(convert_field(size, units, "mgauss")),
            "heading_deg": float(np.degrees(size_h / horizontal)), "how_to_measure": how, **extra}


def attitude_offset_error(b_body: np.ndarray, error_rad: np.ndarray) -> np.ndarray:
    """The body-frame vector the offsets absorb when the logged attitude is off by the small rotation
    ``error_rad`` (R_logged = R_true exp([error]x), a body-frame rotation vector: roll, pitch, yaw errors), at the
    body field ``b_body``: the expected field R_logged^T f = exp(-[error]x) b differs from the true b by
    -error x b, which the offsets take up as +error x b (size |B| sin(err) across the axis, to first order)."""
    return np.cross(np.asarray(error_rad, dtype=np.float64), np.asarray(b_body, dtype=np.float64))


def assumed_terms(f_ned: np.ndarray, attitude, units: str, *,
                  date_rate_ned: np.ndarray | None = None, field_model: str = "wmm2025") -> dict[str, Any]:
    """The assumed terms of a still fit at the mean model field ``f_ned`` (samples' units) and the mean logged
    attitude ``attitude`` (body to NED); ``date_rate_ned``: the model field's rate (units per year) where the date
    is assumed (None: the log's own time was used, no term)."""
    R = attitude.as_matrix()                      # body -> NED
    b = R.T @ f_ned
    H = float(np.hypot(f_ned[0], f_ned[1]))
    terms = []
    sig = convert_field(np.asarray(FIELD_MODEL_ERROR_NT), "nT", units)
    x, y, z = (f"{v:g}" for v in FIELD_MODEL_ERROR_NT)
    terms.append(_term(f"the field model's error ({error_model_basis(field_model)}: X/Y/Z {x}/{y}/{z} nT rms, "
                       "mostly the crustal field)", R.T @ np.diag(sig ** 2) @ R, H, units,
                       "measure the field on site with a reference magnetometer or a survey, or fly turns: offsets "
                       "from turns do not take up a constant field error"))
    if date_rate_ned is not None:
        d = R.T @ (np.asarray(date_rate_ned, dtype=np.float64) * DATE_ERROR_YR)
        terms.append(_term(f"the assumed date's secular variation ({DATE_ERROR_YR:g} year of date error)",
                           np.outer(d, d), H, units, "pass the flight's real date (--date) or log with GPS time",
                           error_years=DATE_ERROR_YR))
    tilt = np.radians(TILT_ERROR_DEG)
    per_axis = {k: attitude_offset_error(b, tilt * np.eye(3)[i]) for i, k in enumerate(("roll", "pitch"))}
    terms.append(_term(f"the logged roll and pitch error ({TILT_ERROR_DEG:g} deg per axis assumed)",
                       np.sum([np.outer(v, v) for v in per_axis.values()], axis=0), H, units,
                       "set the vehicle on a level surface and compare the logged roll and pitch with 0 (or trim "
                       "them), or fly turns", prior_deg=TILT_ERROR_DEG,
                       per_axis={k: float(np.linalg.norm(v)) for k, v in per_axis.items()}))
    yaw = R.T @ np.cross(f_ned, np.radians(YAW_PRIOR_DEG) * np.array([0.0, 0.0, 1.0]))
    terms.append(_term(f"the logged yaw error ({YAW_PRIOR_DEG:g} deg assumed, as for every flight fit)",
                       np.outer(yaw, yaw), H, units,
                       "compare the logged yaw with a known heading on the ground or the GPS course on a straight "
                       "windless leg, or fly turns", prior_deg=YAW_PRIOR_DEG))
    level = float(np.sqrt(sum(t["heading_deg"] ** 2 for t in terms)))
    return {"level": level, "term": "what the offsets absorb at the one attitude flown (the field model's error"
            + (", the assumed date" if date_rate_ned is not None else "") + ", the logged attitude's error)",
            "how_to_measure": "fly slow 360 deg yaw turns and banked turns: with turns the offsets are checked by "
                              "rotation", "terms": terms, "horizontal_field": H, "not_determined": NOT_DETERMINED}


def date_rate_ned(position: tuple[float, float, float], date: Any, model: str, units: str) -> np.ndarray:
    """The model field's rate of change (NED, ``units`` per year) at ``position`` (lat, lon, alt km) and ``date``."""
    year = float(decimal_year(date))
    if model == "auto":
        model, _ = automatic_model(year)
    res = geomag_field(position[0], position[1], position[2], year, model=model)
    rate = np.array([float(res.north_rate_nT_yr), float(res.east_rate_nT_yr), float(res.down_rate_nT_yr)])
    return np.asarray(convert_field(rate, "nT", units), dtype=np.float64)


# ------------------------------------------------------------------------------------------ the fit
def _check_strength(raw_strength: float, field_strength: float, samples: FlightSamples) -> None:
    """The units check a still flight allows (no scale is determined): the readings' median strength against the
    field's."""
    ratio = raw_strength / field_strength
    if not 1 / MAX_STRENGTH_RATIO <= ratio <= MAX_STRENGTH_RATIO:
        raise InputError(f"the magnetometer readings are {ratio:.3g} times the model field's strength in "
                         f"{samples.units}: check the units (flight --units)")


def _check_site(samples: FlightSamples, offsets: np.ndarray, gap: float, field_strength: float) -> None:
    """FitRefused where a still fit of onboard-calibrated readings (residual mode) shows a field model that is not
    the flight's (``RESIDUAL_SHARE_MAX``): offsets, or a strength gap, the onboard calibration cannot have left."""
    if not samples.residual_mode:
        return
    mg = convert_field(1.0, samples.units, "mgauss")
    size, allowed = float(np.linalg.norm(offsets)), RESIDUAL_SHARE_MAX * field_strength
    gap_allowed = 3 * convert_field(FIELD_MODEL_ERROR_F_NT, "nT", samples.units) + allowed
    if size <= allowed and abs(gap) <= gap_allowed:
        return
    what = (f"residual offsets of {size * mg:.0f} mGauss" if size > allowed else
            f"a strength {gap * mg:+.0f} mGauss off the model field's")
    raise FitRefused(f"the vehicle barely turned and its onboard-calibrated readings show {what} (more than "
                     f"{100 * RESIDUAL_SHARE_MAX:g} % of the model's {field_strength * mg:.0f} mGauss field"
                     + ("" if size > allowed else f" + 3x its {FIELD_MODEL_ERROR_F_NT * 1e-2:.1f} mGauss error")
                     + f"): either the field model's site or date{f' ({samples.site})' if samples.site else ''} "
                     "is not the flight's (check --lat/--lon/--alt-km and --date, or the log's GPS), or the onboard "
                     "calibration no longer holds (new hard iron near the compass); fly turns so the offsets are "
                     "checked by rotation")


def _lag(lag_s: float | None, firmware_lag_s: float | None, notes: list[str]) -> dict[str, Any]:
    """The lag a still flight is fitted at: given, else the firmware's own delay, else 0 -- never estimated (without
    rotation the expected field does not move with it)."""
    at = float(lag_s) if lag_s is not None else float(firmware_lag_s or 0.0)
    notes.append(f"lag not resolved: the vehicle did not turn (fitted at {at * 1e3:.0f} ms"
                 + (", given" if lag_s is not None else ", the firmware's delay" if firmware_lag_s else "") + ")")
    return {"lag_s": at, "estimated": False, "given": lag_s is not None, "fitted_at_s": at}


def fit_still(st: _Start, reason: str, *, structure: str = "auto", with_signal: bool | None = None,
              lag_s: float | None = None, firmware_lag_s: float | None = None,
              date_rate: np.ndarray | None = None) -> StillFit:
    """The offsets (+ interference term where the signal determines it) of a flight that barely turned, from the
    checks ``checks._start`` made (``st``; ``reason``: its refusal, kept where even this is undetermined). Options as
    ``fit.fit_flight``; ``date_rate``: see ``assumed_terms``."""
    if structure not in ("auto", "offsets"):
        raise FitRefused(f"{reason}; a flight that did not turn determines the offsets only (--model offsets or auto)")
    samples, notes = st.samples, list(st.notes)
    n_par = 3 if with_signal is False or samples.signal is None else 6
    if samples.raw.shape[0] < n_par + MIN_RESIDUAL_DOF:
        raise FitRefused(f"only {samples.raw.shape[0]} usable samples; {reason}")
    signal_ok = _signal_check(samples, st.det, with_signal, notes)
    lag = _lag(lag_s, firmware_lag_s, notes)
    b = samples.expected_body(lag["lag_s"]) if lag["lag_s"] else st.b0
    raw_strength, field_strength = median(row_norms(samples.raw)), median(row_norms(b))
    _check_strength(raw_strength, field_strength, samples)
    w_cov, coverage = (st.w0, st.coverage) if b is st.b0 else coverage_weights(b)
    blocks = time_blocks(b.shape[0])
    s = samples.signal if signal_ok else None
    phi_full = features(samples.raw, s)
    # the robust weights of the richest determined model, shared by both candidates, and one scoring pass for both
    # (the features without the signal are the leading four), as ``choice.score_models``
    full = Problem(phi_full, b, w_cov, blocks)
    _, Theta_r, wr = robust_fit(full, "offsets")
    delta = _huber_delta(full.residual_norms(Theta_r))
    options = ([False, True] if signal_ok else [False]) if with_signal is None else [bool(with_signal)]
    held = heldout_scores(full, [("offsets", phi_full.shape[1] if ws else 4) for ws in options], wr, delta)
    scores = [ModelScore("offsets", ws, sc["heldout"], sc["insample"], True, heldout_plain=sc["heldout_plain"])
              for ws, sc in zip(options, held)]
    chosen = choose(scores)
    sc = held[options.index(chosen.with_signal)]
    theta, Theta = sc["theta"], sc["Theta"]
    prob = full if chosen.with_signal or phi_full.shape[1] == 4 else Problem(phi_full[:, :4], b, w_cov, blocks)
    scores += [ModelScore(m, ws, np.nan, np.nan, False, "the vehicle barely turned: only the offsets are determined")
               for m in STRUCTURES[1:] for ws in options]
    res = prob.phi @ Theta - b
    if not np.all(np.isfinite(theta)):
        raise FitRefused(f"the offsets did not converge to finite numbers; {reason}")
    jack = jackknife(prob, "offsets", wr)
    cov_theta = parameter_covariance(prob.phi, b, theta, "offsets", wr, res, jack)
    R0 = np.eye(3)
    cov12, c_std = propagate(theta, cov_theta, "offsets", chosen.with_signal, R0)
    W1, o, c = unpack(theta, "offsets", chosen.with_signal)
    heading = heading_error_deg(cov_theta, "offsets", chosen.with_signal, b, s, W1, o, c)
    mean_att = samples.ned_to_body(lag["lag_s"]).inv().mean()    # body -> NED, the times clipped to the attitude's
    assumed = assumed_terms(np.mean(samples.field_ned, axis=0), mean_att, samples.units, date_rate_ned=date_rate,
                            field_model=samples.field_model or "wmm2025")
    mg = convert_field(1.0, samples.units, "mgauss")
    gap = raw_strength - field_strength
    notes.append(f"{STILL_VERDICT}: the vehicle barely turned (the field direction varied by "
                 f"{st.det['direction_spread_deg']:.1f} deg rms, {MIN_DIRECTION_SPREAD_DEG:g} needed for a full "
                 f"fit), so the offsets ({np.linalg.norm(o) * mg:.1f} mGauss) hold whatever the model field and the logged "
                 f"attitude get wrong at this attitude: assumed, not predicted, up to {assumed['level']:.2g} deg of "
                 "heading once the vehicle turns (stated apart under 'assumed')")
    notes.append(NOT_DETERMINED)
    _check_site(samples, o, gap, field_strength)
    if abs(gap) > 3 * convert_field(FIELD_MODEL_ERROR_F_NT, "nT", samples.units):
        notes.append(f"the readings' strength differs from the model field's by {gap * mg:+.1f} mGauss (the model's "
                     f"published error: {FIELD_MODEL_ERROR_F_NT * 1e-2:.1f} mGauss rms): the offsets take it up at "
                     "this attitude, whatever its cause (real offsets, a wrong position or date given for the field "
                     "model, magnetic objects near the vehicle)")
    orientation = {"R0": R0, "changed": False, "cost_ratio_vs_identity": 1.0, "euler_zyx_deg": [0.0, 0.0, 0.0],
                   "checked": False}
    return StillFit("offsets", chosen.with_signal, samples.signal_name if chosen.with_signal else None, np.eye(3),
                    o, c, samples.units, lag["lag_s"], orientation, scores, cov12, c_std, weighted_rms(res, w_cov),
                    chosen.heldout_rms, heading, coverage, st.det["direction_spread_deg"],
                    field_strength, 0.0, int(b.shape[0]), float(delta),
                    chosen.heldout_plain, notes, lag, {}, assumed=assumed)


def fit_any(samples: FlightSamples, *, date_rate: np.ndarray | None = None, **options: Any) -> FlightFit:
    """``fit.fit_flight(samples, **options)``; for a flight that barely turned, ``fit_still`` (a ``StillFit``)."""
    try:
        return fit_flight(samples, **options)
    except StillFlight as still:
        keep = {k: options[k] for k in ("structure", "with_signal", "lag_s", "firmware_lag_s") if k in options}
        return fit_still(still.start, str(still), date_rate=date_rate, **keep)


__all__ = ["STILL_VERDICT", "NOT_DETERMINED", "FIELD_MODEL_ERROR_NT", "DATE_ERROR_YR", "TILT_ERROR_DEG", "StillFit",
           "attitude_offset_error", "assumed_terms", "date_rate_ned", "fit_still", "fit_any"]
