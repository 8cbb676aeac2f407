"""Reading the printed parts of a predicted heading error back (``pipeline.prediction_parts``), so that a test adds
them up as a reader would: 'LABEL a / b deg, LABEL c deg' after 'adding in quadrature: '."""

from __future__ import annotations

import math
import re

from compasscal.pipeline.prediction_parts import KEYED_PARTS, SHARED_PARTS

#: how many parts can enter a figure: the per-attitude ones, the largest misfit measure, the shared ones
POSSIBLE_PARTS = len(KEYED_PARTS) + 1 + len(SHARED_PARTS)

#: one part's value at each attitude: '0.41 / 0.54 deg', '0.30 deg' (the same at every attitude), '-' (not there)
VALUE = re.compile(r"(?<![\w.])(\d+\.\d+|-)((?: / (?:\d+\.\d+|-))*) deg")


def parts(text: str, attitudes: int) -> list[list[str]]:
    """The values of the parts printed in ``text`` (after 'adding in quadrature: ', up to 'alternatives', a
    refusal's ') > LIMIT' or the end), as printed, per attitude: [[level parts], [tilt parts]]; a part printed once
    counts at every attitude."""
    text = text.split("adding in quadrature: ", 1)[1].split("alternatives", 1)[0].split(") > ", 1)[0]
    per: list[list[str]] = [[] for _ in range(attitudes)]
    for first, rest in VALUE.findall(text):
        shown = [first] + [v.strip() for v in rest.split(" / ")[1:]]
        shown = shown * attitudes if len(shown) == 1 else shown
        assert len(shown) == attitudes, (text, shown)
        for i, v in enumerate(shown):
            if v != "-":
                per[i].append(v)
    return per


def half_unit(number: str) -> float:
    """Half a unit of the last digit ``number`` is printed with: its rounding."""
    decimals = len(number.split(".")[1]) if "." in number else 0
    return 0.5 * 10.0 ** -decimals


def assert_adds_up(values: list[str], total: str) -> None:
    """The quadrature sum of the parts as printed is the printed ``total`` within their rounding: the total's half
    unit, and each part's, printed or left out for printing as 0 (a vector of errors of at most half a unit each
    moves the sum by at most its norm: sqrt(parts that can enter) x the parts' half unit)."""
    unit = max(half_unit(v) for v in values)
    tol = half_unit(total) + math.sqrt(POSSIBLE_PARTS) * unit
    got = math.sqrt(sum(float(v) ** 2 for v in values))
    assert abs(got - float(total)) <= tol, (values, got, total, tol)
