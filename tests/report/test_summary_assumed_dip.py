"""An assumed dip is printed apart in the summary (issue 20: an assumed term is shown apart, never counted), and not
where the recording measured the dip."""

from __future__ import annotations

import numpy as np

from compasscal.pipeline.run import run_calibration
from compasscal.report.summary import format_calibration
from compasscal.simulation import simulate


def _summary(with_accel: bool) -> tuple[str, dict]:
    rec = simulate(600, motion="sphere", seed=3, dip_deg=67.0).recording
    if not with_accel:
        rec = type(rec)(mag=rec.mag, units=rec.units, t_s=rec.t_s)
    cal = run_calibration(rec, model="full").calibration
    return format_calibration(cal), cal.quality.prediction


def test_an_assumed_dip_is_printed_apart_with_its_span():
    text, pred = _summary(with_accel=False)
    row = next(line for line in text.splitlines() if line.strip().startswith("assumed dip"))
    dip = pred.assumed_dip
    lo, hi = dip["level_from_parameters"]
    assert f"{dip['dip_deg']:g} deg, not measured" in row and "to measure it" in row
    # both spans the JSON carries, as the summary rounds them: level and at 30 deg tilt
    a30, b30 = dip["tilt30_from_parameters"]
    assert f"{lo:.2g}-{hi:.2g} deg level, {a30:.2g}-{b30:.2g} deg at 30 deg tilt; to measure it" in row, row
    assert lo < pred.level_from_parameters < hi   # the stated figure lies inside the span it is shown with


def test_a_measured_dip_is_not_printed_as_assumed():
    text, pred = _summary(with_accel=True)
    assert pred.assumed_dip is None and abs(pred.dip_deg_assumed - 67.0) < 2.0
    assert "assumed dip" not in text
