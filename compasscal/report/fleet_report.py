"""The fleet page: the vehicles that need attention first, then each vehicle's compass trends."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.ticker import MaxNLocator

from ..fleet.health import VehicleHealth
from .figures import AFTER, BEFORE, REFERENCE, new_figure, to_png
from .page import Figure, Section, esc, num, table, write_page

#: vehicles drawn (in rank order); the rest are in the tables only, so a large fleet's page stays readable
MAX_VEHICLE_FIGURES = 60
AXIS_COLOURS = (BEFORE, REFERENCE, AFTER)
COMPASS_MARKERS = ("o", "s", "^", "D")


def trends_figure(health: VehicleHealth) -> bytes:
    """Per compass: offsets (mGauss, each axis), interference magnitude and residual over the vehicle's logs."""
    fig = new_figure(11, 6.5)
    ax_off, ax_drift, ax_int, ax_res = fig.subplots(4, 1, sharex=True)
    for n, tr in enumerate(health.trends):
        x = np.arange(len(tr.source))
        tag = f"compass {tr.instance} ({tr.job})"
        marker = COMPASS_MARKERS[n % len(COMPASS_MARKERS)]
        for k, axis in enumerate("xyz"):
            ax_off.errorbar(x, tr.offset_mgauss[:, k], yerr=np.nan_to_num(tr.offset_std_mgauss[:, k]), marker=marker,
                            ms=4, color=AXIS_COLOURS[k], label=f"{tag} {axis}")
        ax_drift.plot(x, tr.drift_sigma, marker=marker, ms=4, label=tag)
        ax_int.plot(x, tr.interference_mgauss, marker=marker, ms=4, label=tag)
        ax_res.plot(x, tr.residual_mgauss, marker=marker, ms=4, label=tag)
    ax_res.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax_off.set_ylabel("offset, mGauss")
    ax_drift.set_ylabel("drift, sigma")
    ax_int.set_ylabel("|interference|,\nmGauss per unit")
    ax_res.set_ylabel("residual, mGauss")
    ax_res.set_xlabel("calibration (log-time order)")
    for ax in (ax_off, ax_drift, ax_int, ax_res):
        ax.grid(alpha=0.3)
    ax_off.legend(fontsize=7, ncol=3, loc="best")
    ax_drift.legend(fontsize=7, loc="best")
    return to_png(fig)


def _attention(vehicles: list[VehicleHealth]) -> str:
    rows = [[esc(v.vehicle), num(v.score, digits=3), esc(f.kind), esc(f.message), esc(Path(f.source).name)]
            for v in vehicles if v.needs_attention for f in v.findings]
    if not rows:
        return "<p>No vehicle needs attention.</p>"
    return table(rows, ["vehicle", "score", "finding", "detail", "log"], cells_are_html=True)


def _overview(vehicles: list[VehicleHealth]) -> str:
    rows = [[f'<a href="#vehicle-{i}">{esc(v.vehicle)}</a>', num(v.logs), num(v.ok_rows), num(v.failed_rows),
             num(v.score, digits=3), esc("; ".join(f.kind for f in v.findings) or "-")] for i, v in enumerate(vehicles)]
    return table(rows, ["vehicle", "logs", "ok rows", "failed rows", "score", "findings"], cells_are_html=True)


def write_fleet_report(vehicles: list[VehicleHealth], directory: str | os.PathLike, *, rows: int,
                       thresholds_html: str = "") -> Path:
    """Write the fleet page (``index.html`` and its PNGs) into ``directory``; ``vehicles`` ranked as
    ``fleet_health`` returns them. Returns the page's path."""
    sections = [Section("Needs attention", _attention(vehicles) + thresholds_html),
                Section("Vehicles", _overview(vehicles))]
    for i, v in enumerate(vehicles):
        figures = []
        # a trend needs two calibrations of one compass at least
        if any(len(tr.source) > 1 for tr in v.trends) and i < MAX_VEHICLE_FIGURES:
            figures.append(Figure(f"vehicle-{i:04d}", trends_figure(v), f"{v.vehicle}: calibrations in log-time order"))
        detail = table([[esc(tr.job), num(tr.instance), num(len(tr.source)), esc(tr.log_time[0] or "-"),
                         esc(tr.log_time[-1] or "-")] for tr in v.trends],
                       ["job", "compass", "calibrations", "first log", "newest log"], cells_are_html=True) \
            if v.trends else "<p>No successful calibration.</p>"
        sections.append(Section(f"Vehicle {v.vehicle}", detail, figures, anchor=f"vehicle-{i}"))
    intro = (f'<p class="note">{rows} result rows, {len(vehicles)} vehicles; each compass is compared with its own '
             "history (the newest calibration against the median of the earlier ones).</p>")
    return write_page(directory, "compasscal fleet", sections, intro_html=intro)
