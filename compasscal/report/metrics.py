"""Report metrics: the horizontal ellipse (flattening and eccentricity, named correctly), heading deviation during a
constant-rate turn or against a reference heading, and the residual of |b|.

The paper's "eccentricity" (Fig. 5, 0.0626 -> 0.00958) is the *flattening* ``f = 1 - b/a`` of the horizontal ellipse
(from its Table 1: 1 - 471.5/504 = 0.0645), not the textbook eccentricity ``e = sqrt(1 - b^2/a^2)`` (0.353 for the
same axes). Both are reported, each under its own name.

The horizontal ellipse, two definitions (both on the page):

* **model section** (analytic, the clean definition): the fitted ellipsoid ``|W (m - o)| = F`` cut by the plane
  ``m_z = o_z`` is ``u^T (W^T W)[:2, :2] u = F^2`` with ``u = (m - o)_xy``. For the raw data ("before") this is
  the ellipse the calibration removes; for the calibrated data it is the circle of radius F by construction (the
  model's own "after" is always 0, so it says nothing about how well the calibration worked).
* **data fit** (the paper's comparison, the same method before and after): a direct least-squares ellipse fit
  (Fitzgibbon / Halir-Flusser, ellipse-specific conic) to the x-y components of the *horizontal samples*:
  samples within +-``BAND_FRACTION`` of the ellipsoid's z semi-axis from its centre plane (raw: around ``o_z``,
  calibrated: around 0) when that band holds enough samples all round; otherwise, for a level turn (the paper's
  case: the x-y plane of a horizontal rotation), the x-y projection of every sample. The fit uses every selected
  sample (never decimated).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..estimators.ellipse import (BAND_FRACTION, MIN_ELLIPSE_OCTANTS, MIN_ELLIPSE_SAMPLES, eccentricity,  # noqa: F401
                                  ellipse_axes, fit_ellipse, flattening, horizontal_samples)
from ..geometry.heading import level_heading, pitch_roll_from_accel, tilt_compensated_heading, wrap180

#: a recording is a level turn when its tilt stays below this (accelerometer) ...
TURN_MAX_TILT_DEG = 20.0
#: ... or, without accelerometer, when the calibrated z spread is below this fraction of F
TURN_MAX_Z_SPREAD = 0.15
#: and when the heading advances by at least this much in total
TURN_MIN_SWEEP_DEG = 270.0
#: ... at a constant rate: in each quarter of the time axis by at least this share of the fitted line's advance
#: there (``turn_deviation``'s ``min_quarter_share``). In a uniform turn the calibrated heading's error e moves a
#: quarter's advance by at most 2 e: at the smallest sweep (a quarter 67.5 deg) the share falls to 0.5 only where
#: e > 17 deg, far beyond any calibration accepted. A vehicle's flight that turns back and forth (the ArduPlane SITL
#: tlog: -1.5, its heading going back in two quarters) is no turn, whatever its fitted line sweeps.
TURN_MIN_QUARTER_SHARE = 0.5


# ------------------------------------------------------------------------------------------------ ellipse outlines
def ellipse_points(centre, a: float, b: float, angle_deg: float, n: int = 361) -> np.ndarray:
    """Outline of an ellipse, (n, 2)."""
    t = np.linspace(0, 2 * np.pi, n)
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    x, y = a * np.cos(t), b * np.sin(t)
    return np.stack([centre[0] + c * x - s * y, centre[1] + s * x + c * y], 1)


def ellipsoid_section(offset: np.ndarray, matrix: np.ndarray, field_strength: float) -> dict[str, Any]:
    """The fitted ellipsoid ``|W (m - o)| = F`` cut by the plane ``m_z = o_z`` (analytic), in raw x-y."""
    W = np.asarray(matrix, dtype=np.float64)
    A = W.T @ W
    a, b, angle = ellipse_axes(A[:2, :2], float(field_strength) ** 2)
    return {"centre": np.asarray(offset, dtype=np.float64)[:2].copy(), "a": a, "b": b, "angle_deg": angle,
            "flattening": flattening(a, b), "eccentricity": eccentricity(a, b)}


def ellipsoid_projection(offset: np.ndarray, matrix: np.ndarray, field_strength: float,
                         axes: tuple[int, int]) -> dict[str, Any]:
    """Outline (silhouette) of the ellipsoid ``|W (m - o)| = F`` projected onto the coordinate plane ``axes``.

    With ``A = W^T W`` the projection is ``u^T ((A^-1)[axes])^-1 u = F^2`` around ``o[axes]``."""
    W = np.asarray(matrix, dtype=np.float64)
    cov = np.linalg.inv(W.T @ W)
    sub = cov[np.ix_(axes, axes)]
    a, b, angle = ellipse_axes(np.linalg.inv(sub), float(field_strength) ** 2)
    return {"centre": np.asarray(offset, dtype=np.float64)[list(axes)].copy(), "a": a, "b": b, "angle_deg": angle}


# ------------------------------------------------------------------------------------------------ heading
def headings(field: np.ndarray, accel: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, str]:
    """Heading (deg, [0, 360)), reliable mask and method for field samples (N, 3).

    With an accelerometer: tilt-compensated (corrected eq. 3, ``compasscal.geometry.heading``); without: the level heading
    of eq. (1), ``atan2(-y, x)``, which is only right while the sensor is level."""
    field = np.asarray(field, dtype=np.float64)
    if accel is not None:
        pitch, roll = pitch_roll_from_accel(accel)
        res = tilt_compensated_heading(field, pitch, roll)
        return res.heading_deg, ~res.unreliable, "tilt-compensated (pitch and roll from the accelerometer, eq. 3)"
    h = level_heading(field)
    return h, np.isfinite(h), "level heading atan2(-y, x) (eq. 1; no accelerometer, the sensor is assumed level)"


def turn_deviation(heading_deg: np.ndarray, t: np.ndarray | None = None) -> dict[str, Any]:
    """Deviation of a heading series from uniform rotation: a line fitted to the unwrapped heading against time
    (or sample index), and the residual's max |.| and RMS (deg); ``min_quarter_share``: the least, over the four
    quarters of the time axis, of the heading's advance there in the line's direction over the line's advance
    there (1 for a uniform turn; None where a quarter holds fewer than 2 samples: no rate there)."""
    h = np.asarray(heading_deg, dtype=np.float64)
    t = np.arange(h.size, dtype=np.float64) if t is None else np.asarray(t, dtype=np.float64)
    ok = np.isfinite(h) & np.isfinite(t)
    if ok.sum() < 3:
        return {"max_deg": None, "rms_deg": None, "rate_deg_per_unit": None, "sweep_deg": None, "n": int(ok.sum())}
    hu = np.unwrap(h[ok], period=360.0)
    tt = t[ok]
    if not np.ptp(tt) > 0:  # a constant time axis (all samples at one instant) defines no rate
        return {"max_deg": None, "rms_deg": None, "rate_deg_per_unit": None, "sweep_deg": None, "n": int(ok.sum())}
    try:
        coef = np.polyfit(tt - tt[0], hu, 1)
    except (ValueError, np.linalg.LinAlgError):  # degenerate values (e.g. huge time stamps): no line, no metric
        return {"max_deg": None, "rms_deg": None, "rate_deg_per_unit": None, "sweep_deg": None, "n": int(ok.sum())}
    resid = hu - np.polyval(coef, tt - tt[0])
    return {"max_deg": float(np.max(np.abs(resid))), "rms_deg": float(np.sqrt(np.mean(resid ** 2))),
            "rate_deg_per_unit": float(coef[0]), "sweep_deg": float(abs(coef[0]) * (tt[-1] - tt[0])),
            "min_quarter_share": _min_quarter_share(hu, tt, float(coef[0])), "n": int(ok.sum()), "residual": resid,
            "t": tt}


def _min_quarter_share(hu: np.ndarray, t: np.ndarray, rate: float) -> float | None:
    """``turn_deviation``'s ``min_quarter_share`` of the unwrapped heading ``hu`` at the (finite, ordered) ``t``."""
    quarter = np.minimum(((t - t[0]) / (t[-1] - t[0]) * 4).astype(int), 3)
    shares = []
    for q in range(4):
        idx = np.flatnonzero(quarter == q)
        line = rate * (t[idx[-1]] - t[idx[0]]) if idx.size >= 2 else 0.0
        if line == 0:
            return None
        shares.append((hu[idx[-1]] - hu[idx[0]]) / line)
    return float(min(shares))


def reference_deviation(heading_deg: np.ndarray, reference_deg: np.ndarray) -> dict[str, Any]:
    """Heading minus a reference heading after removing the (circular) mean offset: max |.|, RMS and the offset."""
    d = wrap180(np.asarray(heading_deg, dtype=np.float64) - np.asarray(reference_deg, dtype=np.float64))
    ok = np.isfinite(d)
    if ok.sum() < 1:
        return {"max_deg": None, "rms_deg": None, "mean_offset_deg": None, "n": 0}
    offset = math.degrees(math.atan2(np.mean(np.sin(np.radians(d[ok]))), np.mean(np.cos(np.radians(d[ok])))))
    r = wrap180(d - offset)
    return {"max_deg": float(np.nanmax(np.abs(r))), "rms_deg": float(np.sqrt(np.nanmean(r ** 2))),
            "mean_offset_deg": float(offset), "n": int(ok.sum()), "residual": r}


def heading_noise_deg(calibrated: np.ndarray, accel: np.ndarray | None, F: float) -> float | None:
    """The RMS heading scatter the magnetometer's own noise causes sample by sample: the radial residual's robust
    sigma over the horizontal field (across the accelerometer's down, or the x-y plane without one). A heading
    compared with a reference sample by sample cannot agree better than this, whatever the calibration; the
    predicted heading error is the calibration's part alone (what every sample shares)."""
    r = np.linalg.norm(calibrated, axis=1) - F
    if accel is not None:
        down = accel / np.linalg.norm(accel, axis=1, keepdims=True)
        horizontal = np.linalg.norm(np.cross(calibrated, down), axis=1)
    else:
        horizontal = np.linalg.norm(calibrated[:, :2], axis=1)
    ok = np.isfinite(r) & np.isfinite(horizontal)
    if ok.sum() < 10:
        return None
    sigma = 1.4826 * float(np.median(np.abs(r[ok] - np.median(r[ok]))))
    h = float(np.sqrt(np.mean(horizontal[ok] ** -2.0)) ** -1) if np.all(horizontal[ok] > 0) else 0.0
    return math.degrees(sigma / h) if h > 0 else None


# ------------------------------------------------------------------------------------------------ the whole set
def _strip(d: dict | None) -> dict | None:
    """Drop per-sample arrays and turn numpy values into plain floats/lists."""
    if d is None:
        return None
    out = {}
    for k, v in d.items():
        if k in ("residual", "t"):
            continue
        if isinstance(v, np.ndarray):
            v = [float(x) for x in v]
        elif isinstance(v, (np.floating,)):
            v = float(v)
        out[k] = v
    return out


#: the data ellipse's "method" when it was not fitted (the terminal summary without --report)
NOT_FITTED = "in the report (--report): fitted there to the horizontal samples, before and after"


def compute(run, data_ellipse: bool = True) -> dict[str, Any]:
    """Every report metric with the per-sample arrays the figures need (``report_metrics`` drops the arrays).

    ``data_ellipse=False`` leaves out the two ellipse fits to the horizontal samples (before and after): every
    other figure comes from the calibration already fitted, which is what the terminal summary shows."""
    cal = run.calibration
    rec = run.recording
    raw = rec.mag
    calibrated = cal.apply(raw)
    F = float(cal.field_strength)
    out: dict[str, Any] = {"model": cal.model, "units": cal.units, "n_samples": int(len(rec)),
                           "field_strength": F}

    # horizontal ellipse
    try:
        section = ellipsoid_section(cal.offset, cal.matrix, F)
        m_before, m_after, method = horizontal_samples(raw, calibrated, cal.offset, cal.matrix, F)
    except (ValueError, np.linalg.LinAlgError, ZeroDivisionError):
        # a degenerate matrix (a refused or identity-like fit of odd data) has no ellipse: the metric is skipped
        section, m_before, m_after = None, None, None
        method = "n/a: the fitted matrix is degenerate (no ellipsoid to cut or project)"
    before = after = None
    if m_before is not None and not data_ellipse:
        method = NOT_FITTED
    elif m_before is not None:
        try:
            before = fit_ellipse(raw[m_before, 0], raw[m_before, 1])
            after = fit_ellipse(calibrated[m_after, 0], calibrated[m_after, 1])
        except (ValueError, np.linalg.LinAlgError) as exc:
            before = after = None
            method = f"ellipse fit failed ({exc})"
    out["horizontal"] = {"model_section": section, "method": method, "before": before, "after": after,
                         "mask_before": m_before, "mask_after": m_after}

    # heading
    accel = rec.accel_mps2
    if accel is not None and not np.isfinite(accel).all(axis=1).any():
        accel = None
    h_raw, ok_raw, h_method = headings(raw, accel)
    h_cal, ok_cal, _ = headings(calibrated, accel)
    t = rec.t_s if rec.t_s is not None and np.isfinite(rec.t_s).all() else None
    ok = ok_raw & ok_cal
    hb = np.where(ok, h_raw, np.nan)
    ha = np.where(ok, h_cal, np.nan)
    tb = turn_deviation(hb, t)
    ta = turn_deviation(ha, t)
    if accel is not None:
        pitch, roll = pitch_roll_from_accel(accel)
        tilt = np.degrees(np.arccos(np.clip(np.cos(np.radians(pitch)) * np.cos(np.radians(roll)), -1, 1)))
        level = bool(np.nanpercentile(tilt, 95) <= TURN_MAX_TILT_DEG)
        level_why = f"95% of tilts <= {np.nanpercentile(tilt, 95):.1f} deg"
    else:
        z = calibrated[np.isfinite(calibrated[:, 2]), 2]
        spread = float(np.std(z) / F) if z.size > 1 else float("nan")  # no finite sample: not level (no warning)
        level = spread <= TURN_MAX_Z_SPREAD
        level_why = f"calibrated z spread {100 * spread:.1f}% of F"
    sweep = ta["sweep_deg"] or 0.0
    share = ta.get("min_quarter_share")
    steady = share is not None and share >= TURN_MIN_QUARTER_SHARE
    is_turn = level and sweep >= TURN_MIN_SWEEP_DEG and steady
    least = "n/a" if share is None else f"{share:.2g}"
    turn_why = (f"level ({level_why}) and the heading sweeps {sweep:.0f} deg at a constant rate" if is_turn else
                f"{level_why}; heading sweep {sweep:.0f} deg, its least quarter {least} of the uniform rate's "
                f"advance; a turn is level and sweeps >= {TURN_MIN_SWEEP_DEG:g} deg, each quarter at least "
                f"{TURN_MIN_QUARTER_SHARE:g} of the uniform rate's advance")
    heading: dict[str, Any] = {"method": h_method, "time_axis": "t (s)" if t is not None else "sample",
                               "turn": {"applicable": bool(is_turn), "why": turn_why, "before": tb, "after": ta},
                               "reference": None, "before_deg": hb, "after_deg": ha, "t": t}
    if rec.reference_heading_deg is not None and np.isfinite(rec.reference_heading_deg).any():
        ref = np.where(ok, rec.reference_heading_deg, np.nan)
        heading["reference"] = {"before": reference_deviation(hb, ref), "after": reference_deviation(ha, ref),
                                "noise_rms_deg": heading_noise_deg(calibrated, accel, F)}
        heading["reference_deg"] = rec.reference_heading_deg
    out["heading"] = heading

    # |b| residual after calibration
    r = np.linalg.norm(calibrated, axis=1) - F
    r = r[np.isfinite(r)]
    if r.size:
        out["residual"] = {"mean": float(np.mean(r)), "std": float(np.std(r)), "max_abs": float(np.max(np.abs(r))),
                           "std_pct": float(100 * np.std(r) / F), "values": r}
    else:  # no finite calibrated sample: nothing to show, never an exception
        out["residual"] = {"mean": None, "std": None, "max_abs": None, "std_pct": None, "values": r}
    out["calibrated"] = calibrated
    return out


def report_metrics(run, _computed: dict | None = None, data_ellipse: bool = True) -> dict[str, Any]:
    """The report's own numbers (plain Python, JSON-ready): horizontal ellipse flattening and eccentricity before
    and after, heading deviation (constant-rate turn and against a reference heading) and the |b| residual.

    Keys: ``model, units, n_samples, field_strength``, ``horizontal`` {``method``, ``model_section``, ``before``,
    ``after``} each {a, b, angle_deg, flattening, eccentricity, ...} or None, ``heading`` {``method``,
    ``time_axis``, ``turn`` {applicable, why, before, after: {max_deg, rms_deg, rate_deg_per_unit, sweep_deg}},
    ``reference`` None or {before, after: {max_deg, rms_deg, mean_offset_deg}, noise_rms_deg: the scatter the
    magnetometer noise alone causes (``heading_noise_deg``)}}, ``residual`` {mean, std, max_abs,
    std_pct}. ``data_ellipse``: as for ``compute``.
    """
    c = compute(run, data_ellipse) if _computed is None else _computed
    h = c["horizontal"]
    hd = c["heading"]
    return {
        "model": c["model"], "units": c["units"], "n_samples": c["n_samples"], "field_strength": c["field_strength"],
        "horizontal": {"method": h["method"], "model_section": _strip(h["model_section"]),
                       "before": _strip(h["before"]), "after": _strip(h["after"])},
        "heading": {"method": hd["method"], "time_axis": hd["time_axis"],
                    "turn": {"applicable": hd["turn"]["applicable"], "why": hd["turn"]["why"],
                             "before": _strip(hd["turn"]["before"]), "after": _strip(hd["turn"]["after"])},
                    "reference": None if hd["reference"] is None else
                    {"before": _strip(hd["reference"]["before"]), "after": _strip(hd["reference"]["after"]),
                     "noise_rms_deg": hd["reference"].get("noise_rms_deg")}},
        "residual": {k: v for k, v in c["residual"].items() if k != "values"},
    }


def _f(v, digits: int = 4) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float) and not math.isfinite(v):
        return "inf" if v > 0 else "nan"
    return f"{v:.{digits}g}"


def format_report_metrics(metrics: dict[str, Any]) -> str:
    """The report metrics as a compact terminal table (complements ``compasscal.report.summary.format_calibration``)."""
    rows: list[tuple[str, str]] = []
    h = metrics["horizontal"]
    s = h["model_section"]
    rows.append(("horizontal ellipse (model)", "n/a: " + h["method"] if s is None else
                 f"flattening 1-b/a {_f(s['flattening'])}, eccentricity {_f(s['eccentricity'])} (before; section "
                 "z = o_z)"))
    if h["before"] is not None:
        b, a = h["before"], h["after"]
        rows.append(("horizontal ellipse (data)", f"flattening 1-b/a {_f(b['flattening'])} -> {_f(a['flattening'])}, "
                                                  f"eccentricity {_f(b['eccentricity'])} -> {_f(a['eccentricity'])}"))
    else:
        rows.append(("horizontal ellipse (data)", h["method"] if h["method"] == NOT_FITTED else "n/a: " + h["method"]))
    hd = metrics["heading"]
    turn = hd["turn"]
    if turn["applicable"]:
        b, a = turn["before"], turn["after"]
        rows.append(("turn: deviation from uniform", f"max {_f(b['max_deg'], 3)} -> {_f(a['max_deg'], 3)} deg, RMS "
                                                     f"{_f(b['rms_deg'], 3)} -> {_f(a['rms_deg'], 3)} deg"))
    else:
        rows.append(("turn: deviation from uniform", "n/a (not a constant-rate level turn)"))
    if hd["reference"] is not None:
        b, a = hd["reference"]["before"], hd["reference"]["after"]
        rows.append(("heading vs reference", f"max {_f(b['max_deg'], 3)} -> {_f(a['max_deg'], 3)} deg, RMS "
                                             f"{_f(b['rms_deg'], 3)} -> {_f(a['rms_deg'], 3)} deg (mean offset "
                                             f"{_f(a['mean_offset_deg'], 3)} deg removed)"))
        noise = hd["reference"].get("noise_rms_deg")
        if noise is not None:
            rows.append(("  of which sample noise", f"{_f(noise, 3)} deg RMS: the magnetometer's noise over the "
                                                   "horizontal field, in every sample; the predicted heading error "
                                                   "is the calibration's own, shared by all samples"))
    r = metrics["residual"]
    rows.append(("|b| residual after", f"std {_f(r['std'], 3)} {metrics['units']} ({_f(r['std_pct'], 3)} % of F), "
                                       f"max {_f(r['max_abs'], 3)} {metrics['units']}"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
