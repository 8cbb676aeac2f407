"""The heading report: a self-contained HTML page for ``compasscal heading --report DIR``.

``write_heading_report(table, recording, calibration, directory)`` takes the ``HeadingTable`` that
``compasscal.geometry.heading.compute_heading`` made of ``recording`` with ``calibration`` and writes ``DIR/index.html``
with its PNG figures beside it (``compasscal.report.page``): magnetic and true heading against time, pitch and roll,
the disturbance indicators (field ratio and dip error with their thresholds, flagged samples highlighted), the
deviation from the recording's reference heading when it has one (mean offset removed), and the summary numbers
(declination and its uncertainty, true-heading uncertainty, share of disturbed and unreliable samples, warnings).
Every number carries ``data-key``/``data-value`` (see ``heading_report_numbers``). Figures draw at most
``figures.MAX_POINTS`` samples; every number is computed from all samples.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..data.calibration import Calibration, finite_or_none
from ..heading.table import HeadingTable
from ..data.recording import Recording
from matplotlib.figure import Figure as MplFigure

from .figures import AFTER, BEFORE, MAX_POINTS, break_at_wraps, decimate, new_figure, to_png, x_axis
from .metrics import reference_deviation
from .page import Figure, Section, esc, fmt, num, verdict_html, write_page
from .page import table as html_table
from .verdict_box import calibration_facts, export_steps

TITLE = "compasscal heading report"
FLAGGED = "#d62728"
#: true heading: another colour and line style than the magnetic heading (AFTER, solid)
TRUE_HEADING = "#ff7f0e"
#: where the pitch and roll drawn came from (``HeadingTable.tilt``)
TILT_TITLES = {"accel": "from the accelerometer", "attitude": "from the log's attitude",
               "mean": "from one mean level frame"}


def _nanmedian(a: np.ndarray) -> float | None:
    a = np.asarray(a, dtype=np.float64)
    return float(np.nanmedian(a)) if a.size and np.any(np.isfinite(a)) else None


def _reference(table: HeadingTable, recording: Recording) -> dict[str, Any] | None:
    """Heading minus the recording's reference heading, mean offset removed (true heading when known, else
    magnetic: the removed mean absorbs the declination either way)."""
    ref = recording.reference_heading_deg
    if ref is None:
        return None
    ref = np.asarray(ref, dtype=np.float64)
    which = "true" if table.heading_true_deg is not None else "magnetic"
    heading = table.heading_true_deg if table.heading_true_deg is not None else table.heading_mag_deg
    dev = reference_deviation(heading, ref)
    if not dev.get("n"):
        return None
    dev["which"] = which
    dev["reference_deg"] = ref
    return dev


def heading_report_numbers(table: HeadingTable, recording: Recording | None = None) -> dict[str, float | None]:
    """The numbers the page shows, by ``data-key`` (None where not applicable)."""
    n = len(table)
    out: dict[str, float | None] = {
        "samples": float(n),
        "declination_deg": table.declination_deg,
        "declination_uncertainty_deg": finite_or_none(table.declination_uncertainty_deg),
        "inclination_deg": table.inclination_deg,
        "calibration_heading_error_deg": table.calibration_heading_error_deg,
        "heading_true_uncertainty_deg": table.heading_true_uncertainty_summary_deg,
        "expected_field": finite_or_none(table.expected_field),
        "median_field_ratio": _nanmedian(table.field_ratio),
        "reference_dip_deg": finite_or_none(table.reference_dip_deg),
        "median_dip_error_deg": _nanmedian(table.dip_error_deg),
        "disturbed_samples": float(np.sum(table.disturbed)),
        "disturbed_pct": 100.0 * table.disturbed_fraction,
        "unreliable_samples": float(np.sum(table.unreliable)),
        "unreliable_pct": 100.0 * table.unreliable_fraction,
        "field_tolerance_pct": table.thresholds.get("field_tolerance_pct"),
        "dip_tolerance_deg": table.thresholds.get("dip_tolerance_deg"),
        "max_abs_pitch_deg": float(np.nanmax(np.abs(table.pitch_deg))) if n else None,
        "max_abs_roll_deg": float(np.nanmax(np.abs(table.roll_deg))) if n else None,
    }
    if recording is not None:
        ref = _reference(table, recording)
        if ref is not None:
            out["reference_max_deg"] = ref["max_deg"]
            out["reference_rms_deg"] = ref["rms_deg"]
            out["reference_mean_offset_deg"] = ref["mean_offset_deg"]
    return out


# ------------------------------------------------------------------------------------------------ figures
def heading_plot(table: HeadingTable) -> MplFigure:
    """Magnetic heading (solid) and true heading (dashed, another colour), each broken where it wraps at 0/360."""
    n = len(table)
    x, xlabel = x_axis(table.t_s, n)
    idx = decimate(n)
    fig = new_figure(11, 4.2)
    ax = fig.subplots()
    ax.plot(*break_at_wraps(x[idx], table.heading_mag_deg[idx]), lw=0.9, ls="-", color=AFTER,
            label="magnetic heading")
    if table.heading_true_deg is not None:
        ax.plot(*break_at_wraps(x[idx], table.heading_true_deg[idx]), lw=0.9, ls="--", color=TRUE_HEADING,
                label=f"true heading (declination {table.declination_deg:+.2f} deg)")
    bad = np.flatnonzero(table.unreliable)
    if bad.size:
        sel = bad[decimate(bad.size)]
        ax.scatter(x[sel], table.heading_mag_deg[sel], s=10, marker="x", lw=0.6, color=FLAGGED,
                   label=f"unreliable ({bad.size} samples)")
    ax.set_ylim(0, 360)
    ax.set_yticks(range(0, 361, 90))
    ax.set_ylabel("heading (deg, clockwise from north)")
    ax.set_xlabel(xlabel)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, markerscale=3)
    ax.set_title("tilt-compensated heading" + (" (level assumed: no accelerometer)" if table.level_assumed else ""),
                 fontsize=10)
    return fig


def heading_figure(table: HeadingTable) -> bytes:
    return to_png(heading_plot(table))


def attitude_plot(table: HeadingTable) -> MplFigure:
    """Pitch and roll; roll is broken where it wraps at +-180 deg (upside down) rather than drawn across."""
    n = len(table)
    x, xlabel = x_axis(table.t_s, n)
    idx = decimate(n)
    fig = new_figure(11, 3.6)
    ax = fig.subplots()
    ax.plot(x[idx], table.pitch_deg[idx], lw=0.8, color=AFTER, label="pitch (nose up +)")
    ax.plot(*break_at_wraps(x[idx], table.roll_deg[idx]), lw=0.8, ls="-.", color=BEFORE,
            label="roll (right wing down +)")
    ax.axhline(0, color="0.5", lw=0.6)
    ax.set_ylabel("angle (deg)")
    ax.set_xlabel(xlabel)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("pitch and roll " + ("(assumed level: no accelerometer)" if table.level_assumed
                                      else TILT_TITLES.get(table.tilt, "from the accelerometer")), fontsize=10)
    return fig


def attitude_figure(table: HeadingTable) -> bytes:
    return to_png(attitude_plot(table))


def disturbance_figure(table: HeadingTable) -> bytes:
    n = len(table)
    x, xlabel = x_axis(table.t_s, n)
    idx = decimate(n)
    ftol = float(table.thresholds.get("field_tolerance_pct", float("nan")))
    dtol = float(table.thresholds.get("dip_tolerance_deg", float("nan")))
    has_dip = bool(np.any(np.isfinite(table.dip_error_deg)))
    fig = new_figure(11, 6.4 if has_dip else 3.6)
    axes = fig.subplots(2 if has_dip else 1, 1, sharex=True, squeeze=False)[:, 0]
    bad = np.flatnonzero(table.disturbed)
    sel = bad[decimate(bad.size)] if bad.size else bad
    series = [(axes[0], table.field_ratio, 1.0, ftol / 100.0, "|b| / expected field", f"+-{ftol:g} %")]
    if has_dip:
        series.append((axes[1], table.dip_error_deg, 0.0, dtol, "dip error (deg)", f"+-{dtol:g} deg"))
    for ax, y, centre, tol, ylabel, tol_label in series:
        ax.plot(x[idx], y[idx], lw=0.7, color=AFTER, label=ylabel)
        if math.isfinite(tol):
            for s in (-1, 1):
                ax.axhline(centre + s * tol, color="0.3", lw=0.8, ls="--", label=f"threshold {tol_label}" if s > 0
                           else None)
        if sel.size:
            ax.scatter(x[sel], y[sel], s=8, lw=0, color=FLAGGED, label=f"disturbed ({bad.size} samples)")
        ax.axhline(centre, color="0.6", lw=0.5)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, markerscale=2)
    axes[0].set_title(f"field ratio (expected {table.expected_field:.6g} {table.field_units}, "
                      f"{table.expected_field_source})", fontsize=9)
    if has_dip:
        axes[1].set_title(f"measured dip - reference dip ({table.reference_dip_deg:+.2f} deg, "
                          f"{table.reference_dip_source})", fontsize=9)
    axes[-1].set_xlabel(xlabel)
    return to_png(fig)


def reference_figure(table: HeadingTable, ref: dict[str, Any]) -> bytes:
    n = len(table)
    x, xlabel = x_axis(table.t_s, n)
    idx = decimate(n)
    fig = new_figure(11, 4.0)
    ax = fig.subplots()
    r = ref["residual"]
    ax.scatter(x[idx], r[idx], s=3, lw=0, color=AFTER,
               label=f"max {ref['max_deg']:.3g}, RMS {ref['rms_deg']:.3g} deg")
    ax.axhline(0, color="0.5", lw=0.6)
    ax.set_ylabel(f"{ref['which']} heading - reference\n- mean offset (deg)")
    ax.set_xlabel(xlabel)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, markerscale=3)
    ax.set_title(f"deviation from the reference heading (mean offset {ref['mean_offset_deg']:+.3f} deg removed)",
                 fontsize=10)
    return to_png(fig)


# ------------------------------------------------------------------------------------------------ page
def _summary_html(table: HeadingTable, numbers: dict[str, Any], calibration: Calibration,
                  recording: Recording) -> str:
    u = table.field_units
    rows = [
        ["samples", num(int(numbers["samples"]), "samples")],
        [f"declination ({esc(table.model or 'no model')}, east positive)",
         num(numbers["declination_deg"], "declination_deg", 4, "deg")],
        ["declination uncertainty (1 sigma, model)",
         num(numbers["declination_uncertainty_deg"], "declination_uncertainty_deg", 3, "deg")],
        ["inclination (model)", num(numbers["inclination_deg"], "inclination_deg", 4, "deg")],
        ["calibration's predicted heading error at this tilt (median)",
         num(numbers["calibration_heading_error_deg"], "calibration_heading_error_deg", 3, "deg")],
        ["true-heading uncertainty (1 sigma, calibration + declination, RSS)",
         num(numbers["heading_true_uncertainty_deg"], "heading_true_uncertainty_deg", 3, "deg")],
        [f"expected field ({esc(table.expected_field_source)})", num(numbers["expected_field"], "expected_field",
                                                                      6, u)],
        ["median field ratio |b| / expected", num(numbers["median_field_ratio"], "median_field_ratio", 5)],
        [f"reference dip ({esc(table.reference_dip_source or 'none')})",
         num(numbers["reference_dip_deg"], "reference_dip_deg", 4, "deg")],
        ["median dip error", num(numbers["median_dip_error_deg"], "median_dip_error_deg", 3, "deg")],
        [f"disturbed samples (|ratio - 1| &gt; {esc(fmt(numbers['field_tolerance_pct']))} % or |dip error| &gt; "
         f"{esc(fmt(numbers['dip_tolerance_deg']))} deg)",
         num(int(numbers["disturbed_samples"]), "disturbed_samples")],
        ["disturbed share", num(numbers["disturbed_pct"], "disturbed_pct", 4, "%")],
        ["threshold: field ratio tolerance", num(numbers["field_tolerance_pct"], "field_tolerance_pct", 4, "%")],
        ["threshold: dip tolerance", num(numbers["dip_tolerance_deg"], "dip_tolerance_deg", 4, "deg")],
        ["unreliable samples (pitch near +-90 deg, weak horizontal field, accelerating)",
         num(int(numbers["unreliable_samples"]), "unreliable_samples")],
        ["unreliable share", num(numbers["unreliable_pct"], "unreliable_pct", 4, "%")],
        ["largest |pitch|", num(numbers["max_abs_pitch_deg"], "max_abs_pitch_deg", 4, "deg")],
        ["largest |roll|", num(numbers["max_abs_roll_deg"], "max_abs_roll_deg", 4, "deg")],
    ]
    if "reference_rms_deg" in numbers:
        rows += [["vs reference heading: max |deviation| (mean offset removed)",
                  num(numbers["reference_max_deg"], "reference_max_deg", 4, "deg")],
                 ["vs reference heading: RMS deviation",
                  num(numbers["reference_rms_deg"], "reference_rms_deg", 4, "deg")],
                 ["vs reference heading: mean offset removed",
                  num(numbers["reference_mean_offset_deg"], "reference_mean_offset_deg", 4, "deg")]]
    parts = [f'<p class="note">Recording: {esc(recording.source or "?")}; calibration model '
             f'{esc(calibration.model)}, frame {esc(calibration.frame)}, units {esc(calibration.units)}.</p>',
             html_table(rows, ["quantity", "value"], cells_are_html=True)]
    if table.warnings:
        parts.append("<h3>Warnings (conventions, calibration, location)</h3>")
        parts += [f'<div class="warning">{esc(w)}</div>' for w in table.warnings]
    else:
        parts.append('<p class="note">No warnings: the axis/sign convention checks found nothing.</p>')
    if table.notes:
        parts.append("<h3>Notes</h3><ul>" + "".join(f"<li>{esc(n)}</li>" for n in table.notes) + "</ul>")
    return "\n".join(parts)


def _heading_verdict_html(table: HeadingTable, numbers: dict, calibration: Calibration,
                          calibration_path: str | None) -> str:
    """The verdict box: the heading's own figures, the calibration's key figures and its export commands. Accepted,
    as ``compasscal heading`` accepted the run that wrote the page (what it refuses writes no page); the share of
    disturbed samples is stated with what it means (``HeadingTable.disturbed_meaning``), as the summary states it."""
    disturbed = numbers.get("disturbed_pct") or 0.0
    dec = table.declination_deg
    headline = (f"heading of {len(table)} samples, {disturbed:.1f} % disturbed"
                + (f"; true = magnetic + declination {dec:.2f} deg" if dec is not None else
                   "; magnetic only (give --lat, --lon and --date for true heading)"))
    details = calibration_facts(calibration)
    meaning = table.disturbed_meaning()
    if meaning:
        details.append(f"Disturbed samples (|b| or dip beyond the thresholds, drawn in red): {esc(meaning)}.")
    return verdict_html(True, headline, details, export_steps(calibration, calibration_path))


def write_heading_report(table: HeadingTable, recording: Recording, calibration: Calibration,
                         directory: str | os.PathLike, *, calibration_path: str | None = None) -> Path:
    """Write the heading report of ``table`` (``compute_heading(recording, calibration, ...)``) into ``directory``
    (``index.html`` + one PNG per figure). Returns the page's path. The page opens with the verdict box
    (``calibration_path``: the calibration file, for its export commands)."""
    n = len(table)
    if len(recording) != n:
        raise ValueError(f"the heading table has {n} samples, the recording {len(recording)}: pass the recording "
                         "the table was computed from")
    numbers = heading_report_numbers(table, recording)
    ref = _reference(table, recording)
    decimated = f" At most {MAX_POINTS} evenly spaced samples are drawn." if n > MAX_POINTS else ""
    _, x_label = x_axis(table.t_s, n)
    against = "time" if x_label.startswith("time") else "sample number (the recording has no time stamps)"
    heading_note = ('<p class="note">Magnetic heading (tilt-compensated with the accelerometer\'s pitch and roll, '
                    'solid) and, with location and date, true heading = magnetic + declination (dashed), against '
                    f'<span data-key="x_axis">{esc(x_label)}</span>.</p>')
    sections = [
        Section("Summary", _summary_html(table, numbers, calibration, recording), anchor="summary"),
        Section("Heading", heading_note,
                [Figure("heading", heading_figure(table), f"Magnetic and true heading against {against}."
                        + decimated)], anchor="heading"),
    ]
    if not table.level_assumed:  # without an accelerometer pitch and roll are zero by assumption: nothing to draw
        sections.append(Section("Pitch and roll", "", [Figure("attitude", attitude_figure(table),
                                                              "Pitch and roll used for the tilt compensation."
                                                              + decimated)], anchor="attitude"))
    sections += [
        Section("Disturbance indicators",
                '<p class="note">A local disturbance (iron nearby, a current) changes |b| and the dip angle; samples '
                'beyond either threshold are flagged <em>disturbed</em> and drawn in red.</p>',
                [Figure("disturbance", disturbance_figure(table),
                        "Field ratio and dip error with their thresholds; disturbed samples highlighted." + decimated)],
                anchor="disturbance"),
    ]
    if ref is not None:
        sections.append(Section(
            "Against the reference heading",
            f'<p class="note">{esc(ref["which"].capitalize())} heading minus the recording\'s reference heading, '
            f'after removing the circular mean offset ({ref["n"]} samples).</p>',
            [Figure("reference", reference_figure(table, ref),
                    "Deviation from the reference heading, mean offset removed." + decimated)], anchor="reference"))
    return write_page(directory, TITLE, sections,
                      intro_html=_heading_verdict_html(table, numbers, calibration, calibration_path))


__all__ = ["write_heading_report", "heading_report_numbers"]
