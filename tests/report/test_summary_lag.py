"""The magnetometer's timing is stated once: the summary's "magnetometer timing" row and the calibration's note
(pipeline.lag.notes_and_cost) give the same verdict -- compensated, measured but not compensated (with its heading
cost in the note), or within its noise -- never "not significant" beside a note that prices it."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.pipeline import lag
from compasscal.report.summary import format_calibration
from compasscal.simulation import simulate


def summary_row(quality: dict) -> str:
    cal = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="full",
                      frame="sensor", quality=quality)
    return next(line for line in format_calibration(cal).splitlines() if line.startswith("magnetometer timing"))


@pytest.fixture(scope="module")
def rec():
    return simulate(800, motion="sphere", seed=7, duration_s=40.0).recording


@pytest.mark.parametrize("lag_s, std_s, compensated, verdict", [
    (-0.004, 0.0005, False, "measured but not compensated"),     # 8 standard errors, under a quarter sample
    (-0.030, 0.001, True, "compensated (resampled"),
    (-0.004, 0.002, False, "within 3 standard errors of zero"),
])
def test_summary_and_note_agree(rec, lag_s, std_s, compensated, verdict):
    info = {"lag_s": lag_s, "std_s": std_s, "sample_interval_s": 0.05, "compensated": compensated}
    notes, cost, _ = lag.notes_and_cost(info, rec, rec.mag, 60.0)
    row = summary_row({"mag_lag_measured_s": lag_s, "mag_lag_std_s": std_s,
                       "mag_lag_s": lag_s if compensated else None, "lag_heading_error_deg": cost})
    assert verdict in row
    if verdict.startswith("within"):
        assert notes == [] and cost == 0.0      # no lag shown: no note prices one
    else:
        assert len(notes) == 1 and verdict in notes[0] and f"{1e3 * abs(lag_s):.1f} ms (+- {1e3 * std_s:.1f} ms)" in row
        assert cost is not None and cost > 0 and f"costs {cost:.2f} deg" in notes[0]
    assert "not significant" not in row
