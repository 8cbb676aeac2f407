"""PX4's EKF2_MAG_DELAY is "Magnetometer measurement delay relative to IMU measurements" of the vehicle: written only
from a vehicle log (a flight fit, or readings whose provenance names the autopilot that logged them). A CSV's or any
other recording's lag is between its own magnetometer and gyro samples, as the ArduPilot statement says: the value
is only suggested in a comment, with the reason (the old export wrote it as the vehicle's parameter)."""

from __future__ import annotations

import re
from dataclasses import replace

import pytest

from compasscal.export import export_text
from compasscal.export.lag import px4_lag_params, vehicle_log
from compasscal.pipeline import run_calibration
from compasscal.simulation import simulate

from _support.export_helpers import make_cal

ULOG = {"provenance": {"source_format": "ulog", "autopilot": "px4", "instance": 0, "board_rotation": 0}}
CSV = {"provenance": {"source_format": "csv", "autopilot": None}}


def delay_rows(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if "\tEKF2_MAG_DELAY\t" in ln]


@pytest.fixture(scope="module")
def late_cal():
    """A hand-held recording whose magnetometer is 2 samples (20 ms) late: calibrate measures it."""
    rec = simulate(6000, motion="sphere", duration_s=60.0, seed=4).recording
    k = 2
    late = replace(rec, mag=rec.mag[:-k], t_s=rec.t_s[k:], accel_mps2=rec.accel_mps2[k:],
                   gyro_rad_s=rec.gyro_rad_s[k:], reference_heading_deg=None)
    cal = run_calibration(late).calibration
    dt = float(rec.t_s[1] - rec.t_s[0])
    assert cal.quality.mag_lag_s == pytest.approx(-k * dt, abs=0.1 * k * dt)   # the truth, within 10 %
    return cal


def test_a_recording_that_is_no_vehicle_log_gets_the_delay_suggested_not_written(late_cal):
    assert not vehicle_log(late_cal)
    text, _ = export_text(late_cal, "px4")
    assert delay_rows(text) == []
    line = next(ln for ln in text.splitlines() if ln.startswith("# EKF2_MAG_DELAY"))
    measured = -1e3 * late_cal.quality.mag_lag_s
    assert f"not written (suggested {measured:.1f} ms)" in line
    assert "its own sensors' timing, not the vehicle's" in line and "PX4 log exported to CSV" in line
    # a CSV's provenance names no autopilot: the same
    csv = replace(late_cal, metadata={**late_cal.metadata, **CSV})
    assert not vehicle_log(csv) and delay_rows(export_text(csv, "px4")[0]) == []


def test_a_vehicle_log_writes_its_measured_delay(late_cal):
    log = replace(late_cal, metadata={**late_cal.metadata, **ULOG})
    assert vehicle_log(log)
    rows = delay_rows(export_text(log, "px4")[0])
    assert len(rows) == 1
    assert float(rows[0].split("\t")[3]) == pytest.approx(-1e3 * late_cal.quality.mag_lag_s, abs=0.05)
    assert float(rows[0].split("\t")[3]) == pytest.approx(20.0, abs=2.0)       # the simulated 20 ms
    # a flight fit is a vehicle log whatever its provenance says
    flight = make_cal(quality={"mag_lag_s": -0.03}, metadata={"flight": {"format": "ulog", "instance": 0}})
    assert px4_lag_params(flight)[0] == {"EKF2_MAG_DELAY": 30.0}


def test_the_ardupilot_statement_gives_the_same_reason(late_cal):
    """The ArduPilot file's reason agrees with the PX4 rule: a recording's lag is not the vehicle's; a vehicle log's
    is, but calibrate did not fit it at the EKF's delay -- neither states a cost of what the delay leaves."""
    line = next(ln for ln in export_text(late_cal, "ardupilot")[0].splitlines() if "magDelay_ms" in ln)
    assert "between its own magnetometer and gyro samples, not the vehicle's compass timing" in line
    prov = {"source_format": "dataflash", "autopilot": "ardupilot", "instance": 0,
            "onboard_parameters": {"COMPASS_ORIENT": 0, "COMPASS_EXTERNAL": 1}}
    log = replace(late_cal, metadata={**late_cal.metadata, "provenance": prov})
    line = next(ln for ln in export_text(log, "ardupilot")[0].splitlines() if "magDelay_ms" in ln)
    assert "is the vehicle's magnetometer against its gyro, but calibrate did not fit at that delay" in line
    assert "not the vehicle's compass timing" not in line
    assert re.findall(r"costs [0-9.]+ deg", line) == [f"costs {late_cal.quality.lag_heading_error_deg:.2f} deg"]
