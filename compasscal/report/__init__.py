"""Reports people can look at: self-contained HTML pages with PNG figures.

Calibration report::

    from compasscal.pipeline import run_calibration
    from compasscal.report import write_calibration_report, report_metrics, format_report_metrics
    run = run_calibration(recording)
    page = write_calibration_report(run, "report/")      # report/index.html + report/*.png + report_metrics.json
    print(format_report_metrics(report_metrics(run)))     # the report's own numbers in the terminal

The page shows the paper's evaluation (Fig. 4 components, Fig. 5 horizontal ellipse with its flattening -- the
paper's "eccentricity" -- and true eccentricity, Fig. 6 heading in a turn / against a reference), the point clouds
on the fitted ellipsoid, the sphere coverage with the missing orientations, the |b| residual, the parameters with
their uncertainties, every warning and every candidate model. Numbers carry ``data-key``/``data-value``
attributes (e.g. ``<td data-key="offset_x" data-value="18.5">``) so scripts can read them back.

Heading report (``compasscal heading --report DIR``)::

    from compasscal.heading.table import compute_heading
    from compasscal.report import write_heading_report
    page = write_heading_report(compute_heading(recording, calibration), recording, calibration, "out/")

Building other reports (vehicle, heading, ...) with the same page machinery::

    from compasscal.report import Figure, Section, html_page, write_page, table, num, esc
    from compasscal.report.figures import new_figure, to_png, decimate
    fig = new_figure(8, 4); ax = fig.subplots(); ax.plot(...); png = to_png(fig)   # no pyplot, Agg canvas
    sections = [Section("Result", table([["offset z", num(41.0, "offset_z")]], ["what", "value"],
                                        cells_are_html=True),
                        [Figure("z_offset", png, "caption")])]
    html = html_page("Vehicle report", sections)        # str, self-contained (base64 images, inline CSS, no JS)
    path = write_page("out/", "Vehicle report", sections)  # out/index.html + out/z_offset.png, atomically

``Section(heading, html="", figures=[], anchor=None)``: ``html`` is trusted HTML -- escape text with ``esc``;
``Figure(name, png, caption="", alt="")``: ``name`` is the PNG's file stem and must be unique on the page.
"""

import importlib

from .metrics import eccentricity, ellipse_axes, flattening, format_report_metrics, report_metrics
from .page import Figure, Section, esc, fmt, html_page, num, table, write_page

#: the page writers draw figures with matplotlib: imported on first use, so that the report's numbers
#: (``report_metrics``) cost no matplotlib import
_WRITERS = {"write_calibration_report": ".calibration_report", "write_heading_report": ".heading_report",
            "write_vehicle_report": ".vehicle_report",
            "write_refusal_report": ".refusal_report"}


def __getattr__(name: str):
    if name in _WRITERS:
        return getattr(importlib.import_module(_WRITERS[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["write_calibration_report", "write_heading_report", "write_vehicle_report", "write_refusal_report",
           "report_metrics",
           "format_report_metrics", "ellipse_axes", "flattening", "eccentricity", "Figure", "Section", "html_page",
           "write_page", "table", "num", "esc", "fmt"]
