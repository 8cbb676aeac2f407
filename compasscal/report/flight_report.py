"""The ``compasscal flight --report`` page: per compass the calibrated vs expected field over time, the residual
beside the current / throttle, the nested models' held-back residuals and the orientation; the inter-compass angle.
It opens with the verdict box calibrate's page has; a log that yields no calibration gets a refusal page."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..core.units import convert_field
from ..flight.lag import lag_summary
from ..flight.still import STILL_VERDICT, StillFit
from ..flight.workflow import ROTATION_PART, rotation_fixes
from ..quality.verdict import heading_verdict, short_reasons
from .figures import AFTER, BEFORE, REFERENCE, decimate, new_figure, to_png
from .flight_refusal import refusal_figures
from .page import Figure, Section, esc, field_text, table, verdict_html, write_page
from .verdict_box import export_all_step, export_steps, offsets_and_interference


def _field_figure(t, calibrated, expected, units: str) -> bytes:
    fig = new_figure(11, 6)
    axes = fig.subplots(3, 1, sharex=True)
    idx = decimate(t.size)
    for i, (ax, name) in enumerate(zip(axes, "xyz")):
        ax.plot(t[idx], expected[idx, i], color=REFERENCE, lw=1.2, label="expected (model field, logged attitude)")
        ax.plot(t[idx], calibrated[idx, i], color=AFTER, lw=0.7, label="calibrated")
        ax.set_ylabel(f"{name} ({units})")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    return to_png(fig)


def _residual_figure(t, residual_mg, signal, signal_name) -> bytes:
    fig = new_figure(11, 3.2)
    ax = fig.subplots()
    idx = decimate(t.size)
    ax.plot(t[idx], residual_mg[idx], color=BEFORE, lw=0.7, label="|calibrated - expected|")
    ax.set_ylabel("residual (mGauss)")
    ax.set_xlabel("time (s)")
    if signal is not None:
        ax2 = ax.twinx()
        ax2.plot(t[idx], signal[idx], color="#555", lw=0.8, label=signal_name)
        ax2.set_ylabel("current (A)" if signal_name == "current" else "throttle (0-1)")
    return to_png(fig)


def _consistency_html(pair) -> str:
    """The pre-arm verdict on a pair (``compasscal.quality.verdict``: the same sentence as flight's terminal and fleet)."""
    c = pair["consistency"]
    a, b = pair["compasses"]
    kind = "warning" if c.inconsistent or c.disagree else "note"
    return f'<p class="{kind}" data-key="consistency">{esc(c.sentence(f"compasses {a} and {b}"))}</p>'


def _angle_figure(pairs) -> bytes:
    fig = new_figure(11, 3.2)
    ax = fig.subplots()
    for p in pairs:
        idx = decimate(p["t_s"].size)
        a, b = p["compasses"]
        ax.plot(p["t_s"][idx], p["angle_deg"][idx], lw=0.8, label=f"{a}-{b} calibrated")
        ax.plot(p["t_s"][idx], p["angle_before_deg"][idx], lw=0.6, ls=":", label=f"{a}-{b} raw")
    ax.set_ylabel("angle between fields (deg)")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=8)
    return to_png(fig)


def course_check_text(yr: dict) -> str:
    """The GPS course check with its result, not only whether it ran."""
    if yr.get("course_check") != "done":
        return f"GPS course check: {yr.get('course_check') or 'not run'}"
    return (f"GPS course check: logged yaw minus GPS ground course in straight flight, median "
            f"{yr['yaw_minus_course_median_deg']:.1f} deg (interquartile range {yr['yaw_minus_course_iqr_deg']:.1f} "
            f"deg) over {yr['straight_samples']} samples; {yr['caveat']}")


def _flight_verdict_html(result, calibration_paths: dict[int, str] | None, limit_deg: float | None) -> str:
    """The verdict box calibrate's page has: per compass accepted/refused, offsets, interference coefficients, the
    predicted error against the limit, and the export commands."""
    paths = calibration_paths or {}
    accepted = bool(result.compasses)
    details, steps = [], []
    for inst, r in sorted(result.compasses.items()):
        cal = r.calibration
        hv = heading_verdict(cal.quality, limit_deg)
        if isinstance(r.fit, StillFit):
            details.append(f"Compass {inst}: {esc(STILL_VERDICT)}.")
        details.append(f"Compass {inst} (log instance, 0-based): accepted, model {esc(cal.model)}; "
                       f"{esc(offsets_and_interference(cal))}; {esc(hv.sentence())}.")
        steps += [f"Compass {inst}: {step}" for step in export_steps(cal, paths.get(inst))]
    every = export_all_step([r.calibration for _, r in sorted(result.compasses.items())],
                            [paths.get(i, f"instance{i}.json") for i in sorted(result.compasses)],
                            custom=any("--rotation custom" in step for step in steps))
    if every and not any("export refuses" in step for step in steps):   # one file only when each compass exports
        steps.append(every)
    for inst, why in sorted(result.refused.items()):
        details.append(f"Compass {inst}: refused: " + "; ".join(esc(x) for x in short_reasons(why)))
    for pair in result.inter_compass:
        a, b = pair["compasses"]
        details.append(esc(pair["consistency"].sentence(f"compasses {a} and {b}")))
    details.append(esc(course_check_text(result.yaw_reference)))
    n = len(result.compasses)
    # the compass to trust may be one whose calibration export refuses: said where the advice is
    refused_export = ("; export refuses its calibration, see the steps below"
                      if any(step.startswith(f"Compass {result.trusted}: ") and "export refuses" in step
                             for step in steps) else "")
    headline = (f"{n} compass{'es' if n != 1 else ''} calibrated" + (f", {len(result.refused)} refused"
                                                                      if result.refused else "")
                + (f"; trust compass {result.trusted} (lowest held-back residual{refused_export})" if n > 1 else ""))
    return verdict_html(accepted, headline, details, steps)


def _assumed_html(fit) -> str:
    """A still fit's assumed terms: what each moves the offsets by and the heading it costs once the vehicle turns
    -- apart from the predicted error, never counted in it."""
    if not isinstance(fit, StillFit):
        return ""
    rows = [[esc(t["term"]), field_text(t["offset_error_mgauss"], "mgauss"), f"{t['heading_deg']:.2f}",
             esc(t["how_to_measure"])]
            for t in fit.assumed["terms"]]
    return ('<p data-key="assumed">Assumed, not predicted (not judged by --max-heading-error): the offsets absorb '
            "these at the one attitude flown.</p>"
            + table(rows, ["assumed term", "offset error (mGauss)", "heading error once turning, up to (deg)",
                           "how to measure it"], cells_are_html=True))


def _predicted_text(fit) -> str:
    """The predicted heading error, with the part of a mounting rotation the firmware cannot carry where counted."""
    left = fit.prediction_parts.get(ROTATION_PART) if hasattr(fit, "prediction_parts") else None
    return f"{fit.predicted_heading_error_deg:.2f} deg" + (
        "" if left is None else f", of which {left:.2f} deg the {ROTATION_PART} (its own part, RMS over the flight)")


def _lag_text(fit, cost_deg: float | None, cost_end_deg: float | None = None) -> str:
    """The lag as measured (with its standard error, ``flight.lag.lag_summary``), the one the parameters were fitted
    at when that differs (the firmware's own delay), and the heading error of the part no firmware removes (the
    calibration's ``lag_heading_error_deg``; ``cost_end_deg``: at the end of the lag's interval)."""
    text = lag_summary({**fit.lag, "lag_s": fit.lag_s})
    if abs(fit.fitted_lag_s - fit.lag_s) >= 5e-4:
        text += f", fitted at {fit.fitted_lag_s * 1e3:.0f} ms (the delay the firmware applies)"
    if cost_deg:
        text += f"; the part not removed costs {cost_deg:.2f} deg of heading at this flight's turn rates"
        text += "" if cost_end_deg is None else f" ({cost_end_deg:.2f} deg at the end of the lag's interval)"
    return text


def _wander_text(reference_yaw: dict) -> str:
    """The fitted wander of the logged yaw, and whether the calibration kept it ('' when none was fitted)."""
    rms = reference_yaw.get("rms_deg")
    if rms is None or not np.isfinite(rms):
        return ""
    if reference_yaw.get("used", True):
        return f"{rms:.2f} deg rms"
    return f"{rms:.2f} deg rms, not kept: it did not predict the held-back blocks better (see the note below)"


def write_flight_refusal(source: str, reason: str, directory: str | os.PathLike, *, refusal: Any = None) -> Path:
    """The page ``flight --report`` writes when the log yields no calibration: the refusal and its reasons as a
    short list, and what to try; where the ``refusal`` (the exception) carries the refused fit, the figures that
    explain it (``report.flight_refusal``: attitude coverage, the scored models and the prediction)."""
    steps = ["Fly (or replay) a log with turns through every heading and some climbs and descents; check that it "
             "records the magnetometer raw (ArduPilot MAG, PX4 sensor_mag) with attitude and position.",
             "If the refusal is the predicted heading error: a longer flight with more varied attitudes, or raise "
             "--max-heading-error knowingly."]
    if "barely turned" in reason:   # the still-flight path (flight/still.py) was tried and refused too
        steps.insert(0, f"A log that barely turned gives at most {STILL_VERDICT}. For a full calibration fly slow "
                        "360 deg yaw turns and banked turns.")
    if ROTATION_PART in reason:   # refused (or counted) on the rotation the firmware cannot carry: more flying won't do
        steps.insert(0, f"A {ROTATION_PART}: {rotation_fixes()}.")
    box = verdict_html(False, "no calibration from this log", [esc(x) for x in short_reasons(reason, 6)], steps)
    figs = refusal_figures(refusal)
    sections = [Section("Why: the refused fit", '<p class="note">The fit the flight refused, as scored: what it '
                        "saw of the attitudes and what each model left held back.</p>", figs)] if figs else []
    return write_page(directory, f"compasscal flight: {Path(source).name}", sections, intro_html=box)


def write_flight_report(result, directory: str | os.PathLike, *, calibration_paths: dict[int, str] | None = None,
                        max_heading_error_deg: float | None = None) -> Path:
    """Write the report of a ``compasscal.flight.FlightResult`` into ``directory``; returns the page's path.
    ``calibration_paths`` (instance -> file written) names the files in the export commands of the verdict box;
    ``max_heading_error_deg`` the limit the fits were judged against."""
    sections: list[Section] = []
    for inst, r in sorted(result.compasses.items()):
        f, s = r.fit, r.samples
        mg = convert_field(1.0, f.units, "mgauss")
        cal = f.apply(s.raw, s.signal)
        expected = s.expected_body(f.fitted_lag_s)   # the field the parameters were fitted against
        cal_q = r.calibration.quality
        resid = np.linalg.norm(cal - expected, axis=1) * mg
        rows = [[esc(sc.name)] + [field_text(v * mg, "mgauss") if sc.determined else "-"
                                  for v in (sc.heldout_rms, sc.heldout_plain, sc.insample_rms)]
                + [esc(sc.reason or "")] for sc in f.scores]
        still = isinstance(f, StillFit)
        facts = [["what this is", f"<strong>{esc(STILL_VERDICT)}</strong>"]] if still else []
        facts += [["chosen model", esc(f.structure + (" + " + f.signal_name if f.with_signal else ""))],
                  ["held-back residual (Huber / plain)",
                   f"{field_text(f.heldout_rms * mg, 'mgauss')} / {field_text(f.heldout_plain * mg, 'mgauss')} "
                   "mGauss"],
                  ["predicted heading error (level)", _predicted_text(f)],
                  ["lag (magnetometer after attitude)", _lag_text(f, cal_q.lag_heading_error_deg,
                                                                  cal_q.lag_heading_error_interval_deg)],
                  # no orientation check and no yaw wander model without turns
                  ["orientation", "as logged (not checked: the vehicle did not turn)" if still else
                   esc(f"the fitted rotation as the firmware's nearest orientation entry {f.orientation['enum']} "
                       f"(W's rotation: {f.rotation_deg:.2f} deg)" if f.orientation.get("enum") else
                       f"right-angle rotation ZYX {f.orientation['euler_zyx_deg']} deg "
                       f"({'changed' if f.orientation['changed'] else 'as logged'}), plus "
                       f"{f.rotation_deg:.2f} deg in W")],
                  ["attitude coverage", f"{f.coverage:.0%} of 80 cells"]]
        wander = "" if still else _wander_text(f.reference_yaw)
        facts += [["logged yaw wander (fitted)", wander]] if wander else []   # a row with no value is left out
        facts.append(["new heading - logged yaw", f"{r.heading_vs_logged_yaw_deg['median_deg']:.2f} deg median"])
        html = table(facts, cells_are_html=True) + table(
            rows, ["model", "held-back Huber (mGauss)", "held-back plain (mGauss)", "in-sample (mGauss)",
                   "undetermined because"], cells_are_html=True)
        html += "".join(f'<p class="warning">{esc(n)}</p>' for n in f.notes)
        html += _assumed_html(f)
        figs = [Figure(f"field_{inst}", _field_figure(s.t_s, cal, expected, f.units),
                       "calibrated vs expected body-frame field per axis"),
                Figure(f"residual_{inst}", _residual_figure(s.t_s, resid, s.signal, s.signal_name),
                       "residual over time beside the interference signal")]
        sections.append(Section(f"Compass {inst}", html, figs))
    for inst, why in sorted(result.refused.items()):
        sections.append(Section(f"Compass {inst}: refused", f"<p>{esc(why)}</p>"))
    if result.inter_compass:
        rows = [[f"{p['compasses'][0]}-{p['compasses'][1]}", f"{p['median_deg']:.2f}", f"{p['p95_deg']:.2f}",
                 f"{p['median_before_deg']:.2f}"] for p in result.inter_compass]
        html = table(rows, ["pair", "median (deg)", "95 % (deg)", "median raw, uncalibrated (deg)"], cells_are_html=True)
        html += "".join(_consistency_html(p) for p in result.inter_compass)
        html += f"<p>Trust compass {result.trusted} (lowest held-back residual).</p>"
        sections.append(Section("Compasses compared", html, [Figure("inter_compass", _angle_figure(
            result.inter_compass), "angle between the compasses' fields over the flight")]))
    yr = result.yaw_reference
    sections.append(Section("Reference", f"<p>{esc(yr['note'])}</p><p>{esc(course_check_text(yr))}</p>"))
    return write_page(directory, f"compasscal flight: {Path(result.log.source).name}", sections,
                      intro_html=_flight_verdict_html(result, calibration_paths, max_heading_error_deg))
