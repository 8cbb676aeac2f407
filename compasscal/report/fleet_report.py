"""The fleet page: the vehicles that need attention first, then each vehicle's compass trends."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib import dates as mdates
from matplotlib.ticker import MaxNLocator

from ..fleet.health import MID_FIELD_UT, PHYSICAL_UNITS, VehicleHealth
from .figures import AFTER, BEFORE, REFERENCE, new_figure, to_png
from .page import Figure, Section, esc, num, table, write_page

#: vehicles drawn (in rank order); the rest are in the tables only, so a large fleet's page stays readable
MAX_VEHICLE_FIGURES = 60
AXIS_COLOURS = (BEFORE, REFERENCE, AFTER)
COMPASS_MARKERS = ("o", "s", "^", "D")


def _times(tr) -> np.ndarray | None:
    """The logs' UTC times as datetime64, None unless every log has one (then the x axis is the log order)."""
    if not tr.log_time or any(t is None for t in tr.log_time):
        return None
    try:
        return np.array([np.datetime64(str(t).replace("Z", "").split("+")[0], "s") for t in tr.log_time])
    except ValueError:
        return None


def _field_unit(health: VehicleHealth) -> str:
    """The vehicle's trends' unit: mGauss, raw counts, or both (each compass's legend entry says which)."""
    units = sorted({tr.units for tr in health.trends}, key=lambda u: u != PHYSICAL_UNITS)
    return " or ".join(units) or PHYSICAL_UNITS


def _interference_unit(health: VehicleHealth) -> str:
    signals = {s for tr in health.trends for s in tr.interference_signal if s}
    unit = _field_unit(health)
    if signals == {"current"}:
        return f"{unit} per A"
    if signals == {"throttle"}:
        return f"{unit} per\nunit throttle"
    return f"{unit} per A or\nper unit throttle"


def trends_figure(health: VehicleHealth) -> bytes:
    """Per compass: offsets (mGauss, each axis), interference magnitude and residual over the vehicle's logs,
    against the logs' dates when every log has one (else their order); plain tick labels (no offset notation that
    makes noise look like a trend); the legends beside the plots, off the data."""
    fig = new_figure(12.5, 6.5)
    ax_off, ax_drift, ax_int, ax_res = fig.subplots(4, 1, sharex=True)
    dated = all(_times(tr) is not None for tr in health.trends)
    for n, tr in enumerate(health.trends):
        x = _times(tr) if dated else np.arange(len(tr.source))
        tag = f"compass {tr.instance} ({tr.job}" + ("" if tr.units == PHYSICAL_UNITS else f", {tr.units}") + ")"
        marker = COMPASS_MARKERS[n % len(COMPASS_MARKERS)]
        for k, axis in enumerate("xyz"):
            ax_off.errorbar(x, tr.offset[:, k], yerr=np.nan_to_num(tr.offset_std[:, k]), marker=marker,
                            ms=4, color=AXIS_COLOURS[k], label=f"{tag} {axis}")
        ax_drift.plot(x, tr.drift_sigma, marker=marker, ms=4, label=tag)
        ax_int.plot(x, tr.interference, marker=marker, ms=4, label=tag)
        ax_res.plot(x, tr.residual_mgauss, marker=marker, ms=4, label=tag)
    if dated:
        ax_res.set_xlabel("log date (UTC)")
        locator = mdates.AutoDateLocator()
        ax_res.xaxis.set_major_locator(locator)
        ax_res.xaxis.set_major_formatter(mdates.ConciseDateFormatter(locator))
    else:
        ax_res.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax_res.set_xlabel("calibration (log-time order; the logs have no GPS time)")
    ax_off.set_ylabel(f"offset, {_field_unit(health)}")
    ax_drift.set_ylabel("drift, sigma")
    ax_int.set_ylabel(f"|interference|,\n{_interference_unit(health)}")
    ax_res.set_ylabel("residual, mGauss")
    for ax in (ax_off, ax_drift, ax_int, ax_res):
        ax.grid(alpha=0.3)
        formatter = ax.yaxis.get_major_formatter()
        if hasattr(formatter, "set_useOffset"):
            formatter.set_useOffset(False)
    ax_off.legend(fontsize=7, ncol=1, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax_drift.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return to_png(fig)


def _newest_verdict(tr) -> str:
    """The newest calibration's verdict: its own (a still flight's) when it has one, else accepted."""
    return tr.verdict[-1] if tr.verdict and tr.verdict[-1] else "accepted"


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


def _counts_note(vehicles: list[VehicleHealth]) -> str:
    """What the page does with calibrations in raw counts (none: nothing to say)."""
    trends = [tr for v in vehicles for tr in v.trends if tr.units != PHYSICAL_UNITS]
    if not trends:
        return ""
    raw = sorted({tr.units for tr in trends})
    modelled = sum(tr.reference_field[1] for tr in trends)
    # which Earth field each compass's floor was scaled by: the model's at its sites, or the fixed mid-range one
    over = " or ".join(([f"the model's field intensity at its logs' sites (WMM2025 or IGRF-14, from their lat/lon "
                         f"and date: {modelled} of {len(trends)} compass(es))"] if modelled else [])
                       + ([f"a mid-range {MID_FIELD_UT:.1f} uT Earth field (no site in the rows: "
                           f"{len(trends) - modelled} of {len(trends)} compass(es))"] if modelled < len(trends)
                          else []))
    return (f", except calibrations in {' and '.join(raw)} (no scale to a physical unit): those are judged only "
            "against the same compass's earlier calibrations in the same unit (drift in sigma; the drift floor, set "
            f"in uT, scaled by the compass's fitted field over {over}), and "
            "never compared with calibrations in another unit or with other vehicles at a site")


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
        detail = table([[esc(tr.job), num(tr.instance), esc(tr.units), num(len(tr.source)), esc(tr.log_time[0] or "-"),
                         esc(tr.log_time[-1] or "-"), esc(_newest_verdict(tr))] for tr in v.trends],
                       ["job", "compass", "units", "calibrations", "first log", "newest log", "newest calibration"],
                       cells_are_html=True) \
            if v.trends else "<p>No successful calibration.</p>"
        sections.append(Section(f"Vehicle {v.vehicle}", detail, figures, anchor=f"vehicle-{i}"))
    intro = (f'<p class="note">{rows} result rows, {len(vehicles)} vehicles; each compass is compared with its own '
             "history (the newest calibration against the median of the earlier ones). Fields, offsets and "
             "residuals are in mGauss throughout (1 uT = 10 mGauss)" + _counts_note(vehicles) + ".</p>")
    return write_page(directory, "compasscal fleet", sections, intro_html=intro)
