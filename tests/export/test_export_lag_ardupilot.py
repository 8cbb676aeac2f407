"""What an unexported lag means on ArduPilot, whose EKF fuses every compass reading as a fixed delay late (EKF3:
60 ms, AP_NavEKF3.h magDelay_ms): a recording's lag is between its own magnetometer and gyro samples, not the
vehicle's compass timing, so the export and calibrate's note state the delay and no cost of what it leaves (an
outside review found 3-15 deg stated that way from hand-held recordings); the lag's own cost is stated as measured."""

from __future__ import annotations

import re
from dataclasses import replace

import pytest

from compasscal.core.firmware import ARDUPILOT_EKF_MAG_DELAY_MS
from compasscal.export import export_text
from compasscal.pipeline import run_calibration
from compasscal.simulation import simulate


def test_ardupilot_lag_statement_names_the_fixed_delay_and_states_no_cost_a_recording_cannot_give():
    sim = simulate(6000, motion="sphere", duration_s=60.0, seed=4)    # 100 Hz, hand-held rates
    rec = sim.recording
    dt = float(rec.t_s[1] - rec.t_s[0])
    k = 2                                                               # the magnetometer 20 ms late
    late = replace(rec, mag=rec.mag[:-k], t_s=rec.t_s[k:], accel_mps2=rec.accel_mps2[k:],
                   gyro_rad_s=rec.gyro_rad_s[k:], reference_heading_deg=None)
    cal = run_calibration(late).calibration
    q = cal.quality
    assert q.mag_lag_measured_s == pytest.approx(-k * dt, abs=0.1 * k * dt)
    text, _ = export_text(cal, "ardupilot")
    line = next(x for x in text.splitlines() if "magDelay_ms" in x)
    delay = f"{ARDUPILOT_EKF_MAG_DELAY_MS[3]:g} ms late"
    assert delay in line and "not measured here" in line
    # the lag's own cost at the recording's rates, as measured; nothing for the remainder the delay leaves
    assert re.findall(r"costs [0-9.]+ deg", line) == [f"costs {q.lag_heading_error_deg:.2f} deg"]
    # calibrate's own note (the summary's and the report's) says the same
    note = next(w for w in cal.warnings if "magDelay_ms" in w)
    assert delay in note and "not measured here" in note
    # PX4 takes the lag as EKF2_MAG_DELAY instead: no ArduPilot statement in its file
    px4, _ = export_text(cal, "px4")
    assert "magDelay_ms" not in px4


@pytest.mark.parametrize("vehicle", [False, True])
def test_calibrate_and_export_say_the_same_of_whose_lag_it_is(vehicle):
    # a vehicle log given to calibrate (its provenance names the autopilot: data.provenance.vehicle_log) measures
    # the vehicle's lag; calibrate's note, its summary and the export say so alike (calibrate said "not the
    # vehicle's" for a .bin while its export said the vehicle-log version)
    from compasscal.data.provenance import provenance_from_recording
    from compasscal.export.lag import lag_comment
    from compasscal.report.summary import format_calibration

    rec = simulate(6000, motion="sphere", duration_s=60.0, seed=4).recording
    k = 2
    late = replace(rec, mag=rec.mag[:-k], t_s=rec.t_s[k:], accel_mps2=rec.accel_mps2[k:],
                   gyro_rad_s=rec.gyro_rad_s[k:], reference_heading_deg=None)
    if vehicle:
        late = replace(late, source="flight.bin", metadata={"format": "dataflash", "autopilot": "ardupilot"})
    cal = run_calibration(late).calibration
    cal = replace(cal, metadata={**cal.metadata, "provenance": provenance_from_recording(late)})
    theirs = "this log's lag is the vehicle's magnetometer against its gyro"
    ours = "this recording's lag is between its own magnetometer and gyro samples"
    # the summary states ArduPilot's delay for a lag within its noise: the same lag as one of 1 +- 10 ms
    noisy = replace(cal, quality=replace(cal.quality, mag_lag_measured_s=-0.001, mag_lag_std_s=0.01, mag_lag_s=None))
    said = {"note": next(w for w in cal.warnings if "magDelay_ms" in w),
            "summary": next(x for x in format_calibration(noisy).splitlines() if "magnetometer timing" in x),
            "export": next(x for x in lag_comment(cal, "ardupilot") if "magDelay_ms" in x)}
    for where, text in said.items():
        assert (theirs in text, ours in text) == (vehicle, not vehicle), where
