"""The magnetometer's time lag: measured after a first fit (d b/dt = -omega x b), compensated when significant,
stored in the calibration and said in the summary. Simulated lags are whole samples, so the truth is exact."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from compasscal.estimators.timing import kinematic_lag, shift_in_time
from compasscal.pipeline import run_calibration
from compasscal.pipeline.lag import LAG_MIN_SAMPLES, LAG_SIGNIFICANCE_SIGMA
from compasscal.simulation import simulate
from compasscal.report.summary import format_calibration


def _late(rec, k: int):
    """The magnetometer read k samples late: its sample at t shows the field of t - k dt."""
    return replace(rec, mag=rec.mag[:-k], t_s=rec.t_s[k:], accel_mps2=rec.accel_mps2[k:],
                   gyro_rad_s=rec.gyro_rad_s[k:], reference_heading_deg=None)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_late_magnetometer_is_measured_compensated_and_reported(seed):
    sim = simulate(6000, motion="sphere", duration_s=60.0, seed=seed)   # 100 Hz, hand-held rates
    dt = float(sim.recording.t_s[1] - sim.recording.t_s[0])
    run = run_calibration(_late(sim.recording, 1))
    q = run.calibration.quality
    # a whole sample late; the estimate's own standard error (white residuals) is ~0.01 sample here
    assert q["mag_lag_s"] == pytest.approx(-dt, abs=5 * q["mag_lag_std_s"] + 0.02 * dt)
    said = f"lags the gyro/accelerometer by {1e3 * abs(q['mag_lag_s']):.1f} ms"
    assert any(said in w for w in run.calibration.warnings)
    assert "magnetometer timing" in format_calibration(run.calibration)
    # compensated, the fit is as good as on the untouched recording: the truth within its own uncertainty
    err = run.calibration.offset - sim.truth.offset
    assert np.all(np.abs(err) < 5 * run.calibration.offset_std), (err, run.calibration.offset_std)


def test_no_lag_is_not_compensated():
    sim = simulate(6000, motion="sphere", duration_s=60.0, seed=2)
    dt = float(sim.recording.t_s[1] - sim.recording.t_s[0])
    q = run_calibration(sim.recording).calibration.quality
    assert abs(q["mag_lag_measured_s"]) < 0.1 * dt < LAG_MIN_SAMPLES * dt
    assert q["mag_lag_s"] is None


def test_a_slow_recording_does_not_invent_a_lag():
    # tilt-limited and slow: few samples turn fast enough, the estimate is loose and must not be applied
    sim = simulate(1200, motion="tilt", max_tilt_deg=25.0, seed=33)
    est = kinematic_lag(sim.truth.calibration().apply(sim.recording.mag), sim.recording.gyro_rad_s,
                        sim.recording.t_s)
    assert abs(est.lag_s) < LAG_SIGNIFICANCE_SIGMA * est.std_s
    assert run_calibration(sim.recording).calibration.quality.get("mag_lag_s") is None


def test_shift_in_time_interpolates_and_marks_the_extrapolated_ends():
    t = np.arange(10.0)
    v = np.column_stack([t, 2 * t, -t])
    out, inside = shift_in_time(v, t, -1.5)   # late by 1.5: read at t + 1.5
    assert np.allclose(out[inside, 0], t[inside] + 1.5) and inside.sum() == 8 and not inside[-2:].any()


def test_a_lag_that_cannot_be_measured_is_named_as_not_predicted():
    # a slow tilt-limited sweep: too few samples turn faster than the estimator needs
    cal = run_calibration(simulate(1000, motion="tilt", max_tilt_deg=20.0, seed=5).recording).calibration
    pred = cal.quality["predicted_heading_error_deg"]
    assert "mag_lag_s" not in cal.quality and any("timing" in u for u in pred["unpredicted"])
    assert any("leaves out the magnetometer's timing" in w for w in cal.warnings)
