"""The turn metric (deviation from uniform rotation) is stated only for a constant-rate level turn: a level
recording whose heading sweeps far but turns back and forth (the ArduPlane SITL tlog's flight) says n/a, not a
deviation of hundreds of degrees that is the flight's turning, not the calibration's error."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.report.metrics import TURN_MIN_QUARTER_SHARE, turn_deviation
from _support.shared_data import shared_data


def test_a_uniform_turn_advances_its_share_in_every_quarter_and_a_turn_back_does_not():
    t = np.linspace(0, 60, 3000)
    uniform = turn_deviation((10 + 12.0 * t) % 360, t)
    assert uniform["min_quarter_share"] == pytest.approx(1.0, abs=0.01)
    # a once-per-turn heading error of 17 deg (TURN_MIN_QUARTER_SHARE's bound) on a turn of one revolution
    wobble = turn_deviation((10 + 6.0 * t + 17 * np.sin(np.radians(6.0 * t))) % 360, t)
    assert wobble["sweep_deg"] >= 270 and wobble["min_quarter_share"] >= TURN_MIN_QUARTER_SHARE
    # 720 deg one way, then 360 back: its fitted line still sweeps 520 deg
    back = np.where(t < 40, 18.0 * t, 720 - 18.0 * (t - 40))
    turned_back = turn_deviation(back % 360, t)
    assert turned_back["min_quarter_share"] < 0 < turned_back["sweep_deg"]


def test_calibrate_on_the_sitl_tlog_says_the_turn_metric_is_not_applicable(tmp_path, capsys):
    tlog = shared_data("logs/arduplane_sitl_vtol.tlog")
    assert main(["calibrate", str(tlog), "-o", str(tmp_path / "c.json")]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("turn: deviation")]
    assert len(rows) == 1 and "n/a (not a constant-rate level turn)" in rows[0], rows
