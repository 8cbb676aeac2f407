"""The parts of a predicted heading error as a reader can add them: those that enter the figure (in quadrature, at
the attitude it is stated at) apart from the misfit measures that do not (the same misfit measured another way: only
the largest enters, once, ``prediction.measured_misfit_deg``).

Referee L1: ``calibrate`` printed every misfit measure as "of which" while only the largest entered the total
(broad_02: parts 0.14 / 0.11 / 0.87 / 1.38 / 0.77 deg made 1.81 in quadrature for a printed 1.6), and the summary's
parts were the 30-deg-tilt ones under a level total. The summary, the refusal message, the report page and the
vehicle lines all print through here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ..data.quality_record import MISFIT_LABELS, misfit_measures

#: the parts stated per attitude (``{key}_from_<part>``) that enter the figure, in the order they are printed:
#: calibrate's (``prediction._at_dip``) and the vehicle methods' (``vehicle.prediction``)
KEYED_PARTS = (
    ("parameters", "parameters"),
    ("measured_rotation", "gyro-measured mag-to-body rotation"),
    ("correlation", "residuals' correlation in time"),
    ("level_frame", "the level frame and tilt measured from the samples"),
    ("between_circles", "the centre's change between circles"),
    ("heading_coverage", "headings counted unevenly (the vehicle standing)"),
    ("given_heading", "the given heading (--heading-std)"),
    ("soft_iron", "the vehicle's soft iron the turn shows"),
)
#: the parts the same at every attitude that enter the figure in quadrature (``pipeline.run``, ``complete_prediction``)
SHARED_PARTS = (("from_residual_beyond_noise", "residual beyond the noise"),
                ("from_lag", "magnetometer lag, not removed by the firmware (not limited)"))
LAG = "from_lag"
ATTITUDES = {"level": "level", "tilt30": "30 deg tilt"}


def _number(value: Any) -> float | None:
    return float(value) if isinstance(value, (int, float)) and value == value else None


def parts_at(pred: Mapping[str, Any], key: str, lag: bool = True) -> tuple[list[tuple[str, float]],
                                                                            list[tuple[str, float]]]:
    """(label, deg) of the parts that enter the figure at ``key`` (level / tilt30), which add to it in quadrature
    (less the lag's with ``lag`` False), and of the misfit measures that do not (the largest of them is among the
    first)."""
    counted: list[tuple[str, float]] = []
    for part, label in KEYED_PARTS:
        value = _number(pred.get(f"{key}_from_{part}"))
        if value is not None:
            counted.append((label, value))
    measures = {k: v for k, v in misfit_measures(dict(pred), key).items() if _number(v) is not None}
    largest = max(measures, key=lambda k: measures[k], default=None)
    if largest is not None:
        counted.append((MISFIT_LABELS[largest], measures[largest]))
    for name, label in SHARED_PARTS:
        value = _number(pred.get(name))
        if value is not None and (lag or name != LAG):
            counted.append((label, value))
    others = [(MISFIT_LABELS[k], v) for k, v in measures.items() if k != largest]
    return counted, others


def _joined(per_key: list[list[tuple[str, float]]], digits: int) -> str:
    """'a 0.41 / 0.54 deg, b 0.30 deg': each label once, with its value at every attitude ('-': not there), once
    where they print the same; a part that prints as 0 at every attitude is left out (it adds nothing shown)."""
    shown_zero = 0.5 * 10.0 ** -digits
    labels = list(dict.fromkeys(label for parts in per_key for label, v in parts if abs(v) >= shown_zero))
    out = []
    for label in labels:
        shown = [next((f"{v:.{digits}f}" for lab, v in parts if lab == label), "-") for parts in per_key]
        out.append(f"{label} {shown[0] if len(set(shown)) == 1 else ' / '.join(shown)} deg")
    return ", ".join(out)


def _decimals(figures: list[float | None]) -> int:
    """2 decimals, more for a figure under 0.1 deg (0.028 deg: 3), so that its parts show what they add."""
    largest = max((f for f in figures if f is not None and f > 0), default=1.0)
    return max(2, 1 - math.floor(math.log10(largest)))


def parts_text(pred: Mapping[str, Any] | Any, keys: tuple[str, ...] = ("level", "tilt30"), digits: int | None = None,
               lag: bool = True) -> tuple[str, str, str]:
    """(attitudes, parts, alternatives) of a prediction (a mapping or the quality record) at the attitudes ``keys``
    whose figure is stated: ('level / 30 deg tilt', 'parameters 0.41 / 0.54 deg, ...', 'model misfit 0.87 deg'),
    the parts those that add in quadrature to the figure at each attitude (``parts_at``), the alternatives the
    misfit measures that do not; '' where there is none. ``digits``: decimals (None: 2, more for a figure under
    0.1 deg)."""
    record = pred if isinstance(pred, Mapping) else pred.to_dict()
    keys = tuple(k for k in keys if _number(record.get(k)) is not None) or keys[:1]
    found = [parts_at(record, k, lag) for k in keys]
    digits = _decimals([_number(record.get(k)) for k in keys]) if digits is None else digits
    return (" / ".join(ATTITUDES[k] for k in keys), _joined([c for c, _ in found], digits),
            _joined([o for _, o in found], digits))


#: what the alternatives are, where they are printed
ALTERNATIVES = ("the misfit left in the field measured another way: only the largest measure enters the figure, "
                "once")


__all__ = ["KEYED_PARTS", "MISFIT_LABELS", "SHARED_PARTS", "ALTERNATIVES", "parts_at", "parts_text"]
