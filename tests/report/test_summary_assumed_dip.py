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
    lo, mid, hi = dip["dips_deg"]
    assert f"stated and judged at {hi:g} deg, the upper end of the {lo:g}-{hi:g} deg" in row and "to measure it" in row
    # the whole prediction at each dip of the span, as the summary rounds it: level and at 30 deg tilt
    level, tilt = dip["level"], dip["tilt30"]
    assert (f"{level[0]:.2g} / {level[1]:.2g} / {level[2]:.2g} deg level, {tilt[0]:.2g} / {tilt[1]:.2g} / "
            f"{tilt[2]:.2g} deg at 30 deg tilt") in row, row
    # the stated figure is the span's upper end, the one the refusal threshold judges
    assert (pred.level, pred.tilt30) == (level[2], tilt[2]) and pred.dip_deg == hi and pred.dip_measured is False
    assert f"{pred.level:.2g} deg level" in text


def test_a_measured_dip_is_not_printed_as_assumed():
    text, pred = _summary(with_accel=True)
    assert pred.assumed_dip is None and abs(pred.dip_deg - 67.0) < 2.0 and pred.dip_measured is True
    assert pred.dip_deg_assumed is None   # the old key, which held a measured dip, is no longer written
    assert "assumed dip" not in text
