"""The figures of a ``flight --report`` refusal page, from what the refusal carries (``flight.workflow.FlightRefused``:
the refused fit and its samples): the attitude coverage the fit saw, and the models it scored with the prediction
that refused the chosen one. A refusal that carries no fit (the log could not be read, no model was determined)
gets none: there is nothing measured to draw."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core.units import convert_field
from ..flight.scoring import N_CELLS
from ..flight.workflow import ROTATION_PART
from ..quality import figures as quality
from . import figures
from .figures import AFTER, BEFORE, new_figure, to_png
from .page import Figure

#: field direction label of the coverage map: the expected field (model field turned by the logged attitude)
FIELD_LABEL = "expected field direction in body axes (model field through the logged attitude)"


def _coverage(fit, samples) -> Figure:
    lag = fit.fitted_lag_s
    b = samples.expected_body(lag)
    down = samples.to_body(np.tile([0.0, 0.0, 1.0], (b.shape[0], 1)), lag)   # gravity's direction in body axes
    cov = quality.coverage(b, -down)        # coverage takes the accelerometer's sense: -gravity
    png = figures.coverage_figure(cov.field_counts, list(cov.missing_field_regions), figures.cell_counts(down),
                                  list(cov.missing_attitudes), field_label=FIELD_LABEL)
    n = b.shape[0]
    drawn = (f"{n} samples, those the fit used" if n == fit.n_samples
             else f"{n} samples drawn; the fit used {fit.n_samples}")
    caption = (f"Attitude coverage of the refused fit ({drawn}): samples per cell of {quality.COVERAGE_CELLS} "
               "equal-area cells of the expected field direction (top) and of gravity (bottom) in body axes, from the "
               f"logged attitude; empty cells marked ({cov.field_fraction:.0%} of the map's field-direction cells "
               f"occupied). The fit's own measure: {fit.coverage:.0%} of its {N_CELLS} field-direction cells")
    return Figure("coverage", png, caption, "attitude coverage map")


def _models(fit, limit_deg: float | None) -> Figure:
    mg = convert_field(1.0, fit.units, "mgauss")
    scores = list(fit.scores)
    fig = new_figure(11, 0.45 * len(scores) + 1.6)
    ax = fig.subplots()
    y = np.arange(len(scores))
    for i, sc in enumerate(scores):
        if not sc.determined:
            ax.text(0, i, "  undetermined" + (f": {sc.reason[:70]}" if sc.reason else ""), va="center", fontsize=8)
            continue
        chosen = sc.structure == fit.structure and sc.with_signal == fit.with_signal
        ax.barh(i, sc.heldout_rms * mg, color=BEFORE if chosen else AFTER, hatch="//" if sc.firmware else None,
                edgecolor="k" if sc.firmware else None)
    ax.set_yticks(y, [sc.name + (" (chosen)" if sc.structure == fit.structure and sc.with_signal == fit.with_signal
                                 else "") + (" (firmware cannot take it)" if sc.firmware else "") for sc in scores])
    ax.invert_yaxis()
    ax.set_xlabel("held-back residual, Huber RMS (mGauss)")
    limit = "" if limit_deg is None else f" > the {limit_deg:g} deg limit"
    ax.set_title(f"chosen {fit.structure}{' + interference' if fit.with_signal else ''}: predicted heading error "
                 f"{fit.predicted_heading_error_deg:.2f} deg{limit}", fontsize=10)
    left = fit.prediction_parts.get(ROTATION_PART)
    caption = (f"The models the flight scored: held-back residual of each (Huber RMS, mGauss; undetermined ones "
               f"named, not drawn; hatched: not a candidate, the firmware cannot take it). The chosen model "
               f"({fit.structure}) predicts {fit.predicted_heading_error_deg:.2f} deg of heading error{limit}: "
               "the whole of flight's prediction, its parameters' uncertainty from this flight (residual noise "
               "widened for correlation, a block jackknife and, where measured, the lag's error)"
               + ("" if left is None else
                  f" and, its own part, {left:.2f} deg: the {ROTATION_PART} (the RMS over the flight of the heading "
                  "difference between the chosen model and the better-fitting rotation model the firmware cannot "
                  "take): re-mount the compass, fly a firmware with custom compass rotation, or raise "
                  "--max-heading-error to accept it"))
    return Figure("models", to_png(fig), caption, "held-back residual per scored model")


def refusal_figures(refusal: Any) -> list[Figure]:
    """The refusal page's figures from ``refusal`` (an exception; a FlightRefused carries ``fit`` and ``samples``)."""
    fit, samples = getattr(refusal, "fit", None), getattr(refusal, "samples", None)
    if fit is None:
        return []
    limit = (getattr(refusal, "reason", None) or {}).get("limit_deg")
    out = [] if samples is None else [_coverage(fit, samples)]
    return out + [_models(fit, limit)]


__all__ = ["refusal_figures"]
