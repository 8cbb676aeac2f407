"""The report of a refused calibration: the reason, the coverage of what was recorded and the orientations to add.

A refusal is when the user most needs to see the data: which way the sensor was turned, and which way it never
was. There is no accepted fit to calibrate the readings with, so the field directions are those of the raw
readings centred at their mid-range ((max + min) / 2 per axis, the paper's eq. 7): a hard-iron offset larger than
the field would otherwise point every raw reading the same way. The attitudes (gravity directions) need no
calibration.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..quality import figures as quality
from ..core.errors import CompassCalError
from ..data.preprocess import clean, quasi_static_mask
from ..data.recording import Recording
from . import figures
from ..quality.verdict import short_reasons
from .page import Figure, Section, esc, num, table, verdict_html, write_page

PAGE_NAME = "index.html"
FIELD_LABEL = "raw field direction (centred at mid-range) in sensor axes"


def refusal_coverage(recording: Recording, *, use_accel: bool = True) -> tuple[Recording, quality.Coverage]:
    """The cleaned recording (the raw one, finite rows only, when cleaning itself fails) and the coverage of its
    mid-range-centred field directions and, with ``use_accel`` and quasi-static accelerometer samples, of its
    attitudes."""
    try:
        rec = clean(recording).recording
    except CompassCalError:  # a report of what there is beats none: the refusal itself is raised anyway
        rec = recording.select(np.isfinite(recording.mag).all(axis=1))
    mag = rec.mag
    centre = (np.nanmax(mag, axis=0) + np.nanmin(mag, axis=0)) / 2 if len(rec) else np.zeros(3)
    accel = None
    if use_accel and rec.accel_mps2 is not None and len(rec):
        static = quasi_static_mask(rec)
        accel = rec.accel_mps2[static] if static.any() else None
    return rec, quality.coverage(mag - centre, accel)


def _next_steps(cov: quality.Coverage, has_attitudes: bool) -> list[str]:
    steps = []
    if has_attitudes and cov.missing_attitudes:
        steps.append("Record again and hold the sensor in the missing attitudes too: <b data-key=\"record_attitudes\">"
                     + esc(", ".join(cov.missing_attitudes)) + "</b>.")
    if cov.missing_field_regions:
        steps.append("Turn it until the field also points along <b data-key=\"record_field_directions\">"
                     + esc(", ".join(cov.missing_field_regions)) + "</b> (sensor axes).")
    if not steps:
        steps.append("The coverage has no missing region: the reason above is what failed; record a longer, "
                     "slower rotation away from iron and currents, or try a simpler <code>--model</code>.")
    steps.append("Then: <code>compasscal calibrate NEW-RECORDING -o cal.json --report DIR</code>. A vehicle that "
                 "cannot be tipped over: <code>compasscal vehicle --help</code>.")
    return steps


def write_refusal_report(recording: Recording, reason: str, directory: str | os.PathLike, *,
                         use_accel: bool = True, title: str | None = None,
                         next_steps: list[str] | None = None) -> Path:
    """Write the report of a refused calibration of ``recording`` into ``directory`` (``index.html`` and the PNG
    figures, atomically): the refusal ``reason`` in the verdict box, which orientations to record (or, for a
    command whose recording is no whole-sphere rotation, its own ``next_steps``, trusted HTML), the coverage map
    and the raw field components. Returns the page's path."""
    rec, cov = refusal_coverage(recording, use_accel=use_accel)
    has_attitudes = cov.gravity_fraction is not None
    source = recording.source or "recording"
    title = title or f"Calibration refused: {os.path.basename(str(source)) or source}"
    gravity_counts = None
    if has_attitudes:
        static = quasi_static_mask(rec)
        assert rec.accel_mps2 is not None  # attitudes come from an accelerometer
        gravity_counts = figures.cell_counts(-rec.accel_mps2[static])
    rows = [["samples read", num(len(recording), "n_input_samples")],
            ["samples after cleaning", num(len(rec), "n_samples")],
            ["field-direction coverage (raw, centred)", num(100 * cov.field_fraction, "field_coverage_pct", 3,
                                                           "% of cells")],
            ["missing field directions", esc(", ".join(cov.missing_field_regions) or "none")],
            ["attitude coverage (gravity directions)",
             num(None if cov.gravity_fraction is None else 100 * cov.gravity_fraction, "attitude_coverage_pct", 3,
                 "% of cells")],
            ["missing attitudes", esc(", ".join(cov.missing_attitudes) or
                                      ("none" if has_attitudes else "n/a (no quasi-static accelerometer samples)"))]]
    if cov.max_tilt_deg is not None:
        rows.append(["largest tilt seen", num(cov.max_tilt_deg, "max_tilt_deg", 3, "deg")])
    # a long reason ("a; b; c ...", 700 characters) is a short headline and a list, not one long heading
    clauses = short_reasons(reason)
    headline = clauses[0] if clauses else str(reason)
    details = [esc(c) for c in clauses[1:]] + [f"No calibration was written; {len(rec)} samples after cleaning."]
    verdict = verdict_html(False, headline, details,
                           _next_steps(cov, has_attitudes) if next_steps is None else next_steps)
    sections = [
        Section("Coverage", table(rows, ["figure", "value"], cells_are_html=True)
                + '<p class="note">No fit was accepted, so the field directions are the raw readings centred at '
                  'their mid-range ((max + min) / 2 per axis); attitudes are the accelerometer\'s gravity '
                  'directions while the sensor was still.</p>',
                [Figure("coverage", figures.coverage_figure(cov.field_counts, list(cov.missing_field_regions),
                                                            gravity_counts, list(cov.missing_attitudes),
                                                            field_label=FIELD_LABEL),
                        "Sphere coverage of what was recorded: samples per equal-area cell; empty cells marked")],
                anchor="coverage"),
    ]
    if len(rec):
        _, x_label = figures.x_axis(rec.t_s, len(rec))
        sections.append(Section(
            "Raw field components",
            f'<p class="note">Raw readings per axis, against <span data-key="x_axis">{esc(x_label)}</span>.</p>',
            [Figure("components", figures.components_figure(rec.mag, None, rec.t_s, rec.units, None),
                    "Raw field components (no calibration to apply)")], anchor="components"))
    intro = verdict + (f"<p>Source: <code>{esc(source)}</code>; units {esc(rec.units)}.</p>")
    return write_page(Path(directory), title, sections, filename=PAGE_NAME, intro_html=intro)


__all__ = ["write_refusal_report", "refusal_coverage"]
