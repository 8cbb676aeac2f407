"""fleet's calibrate job records ``provenance.signal_range`` as calibrate does (``cli.common.add_signal_range``): the
current over an ArduPilot log whose onboard motor compensation (COMPASS_MOT_X, per amp) acts on the fitted compass,
which export's motor rule reads to keep or zero that term. Before, fleet's files lacked it and export assumed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.data.calibration import Calibration
from compasscal.fleet import FleetOptions
from _support.log_writers import write_dataflash

#: a flight's battery current (A), as tests/export/test_export_motor_rule.py's FLIGHT_A
FLIGHT_A = (5.0, 40.0)
#: COMPASS_MOTCT 2 (per amp) with a motor term on the first compass, and its device id (HMC5883 on bus 1)
PARAMS = {"COMPASS_MOTCT": 2.0, "COMPASS_MOT_X": 3.0, "COMPASS_MOT_Y": 0.0, "COMPASS_MOT_Z": 0.0,
          "COMPASS_DEV_ID": float(1 | (1 << 3) | (0x1E << 8) | (0x0D << 16))}


@pytest.fixture(scope="module")
def motor_log(tmp_path_factory):
    rng = np.random.default_rng(7)
    d = rng.normal(size=(400, 3))
    raw = 500.0 * d / np.linalg.norm(d, axis=1, keepdims=True) + np.array([80.0, -30.0, 120.0])
    folder = tmp_path_factory.mktemp("motor")
    (folder / "uav").mkdir()
    path, _ = write_dataflash(folder / "uav" / "log.bin", {0: raw}, PARAMS, current=np.linspace(*FLIGHT_A, 400))
    return path


def test_fleet_records_the_signal_range_as_calibrate(motor_log, tmp_path, capsys):
    from compasscal.fleet import read_rows
    from compasscal.fleet.dataset import row_calibration_path

    fit = ["--no-accel", "--max-heading-error", "90"]
    assert main(["calibrate", str(motor_log), *fit, "-o", str(tmp_path / "alone.json"), "-q"]) == 0
    alone = Calibration.load(tmp_path / "alone.json").metadata["provenance"]["signal_range"]
    assert alone["signal"] == "current" and alone["min"] == pytest.approx(FLIGHT_A[0], abs=0.05)
    assert alone["max"] == pytest.approx(FLIGHT_A[1], abs=0.05)
    out = tmp_path / "fleet"
    assert main(["fleet", str(motor_log.parent), "--out", str(out), "--job", "calibrate", *fit,
                 "--workers", "1"]) == 0
    (row,) = read_rows(out)
    assert row["status"] == "ok", row["message"]
    saved = json.loads(row_calibration_path(out, row).read_text())
    assert saved["provenance"]["signal_range"] == alone


def test_the_function_is_no_option_of_the_fit():
    """A result made with or without it is the same fit: the dataset's options fingerprint does not change."""
    from compasscal.cli.common import add_signal_range

    plain = FleetOptions(job="calibrate")
    assert FleetOptions(job="calibrate", signal_range=add_signal_range).fingerprint == plain.fingerprint
