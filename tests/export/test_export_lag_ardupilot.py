"""What an unexported lag costs on ArduPilot, whose EKF fuses every compass reading as a fixed delay late (EKF3:
60 ms, AP_NavEKF3.h magDelay_ms): the cost of the measured lag minus that delay, checked on a simulation with a
known lag against the heading error the EKF's pairing causes with the true attitude."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from compasscal.core.firmware import ARDUPILOT_EKF_MAG_DELAY_MS, ardupilot_residual
from compasscal.export import export_text
from compasscal.geometry.heading import heading_from_rotation
from compasscal.pipeline import run_calibration
from compasscal.pipeline.lag import LAG_AVERAGING_S
from compasscal.simulation import simulate


def _paired_cost_deg(sim, m: int) -> float:
    """RMS over LAG_AVERAGING_S windows of the heading error when the field of time j is paired with the attitude
    of time j - m (m > 0: the EKF takes the attitude m samples before the one the reading belongs to)."""
    b, R, t = sim.field_body, sim.R_body_to_ned, sim.recording.t_s
    err = heading_from_rotation(b[m:], R[:-m]).heading_deg - heading_from_rotation(b[m:], R[m:]).heading_deg
    err = (err + 180.0) % 360.0 - 180.0
    window = np.floor((t[m:] - t[m]) / LAG_AVERAGING_S).astype(int)
    means = np.bincount(window, weights=err) / np.bincount(window)
    return float(np.sqrt(np.mean(means ** 2)))


def test_ardupilot_cost_is_that_of_the_lag_minus_the_ekf_delay():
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
    stated = float(line.split("which costs ")[1].split(" deg")[0])
    # the reading stamped t is the field of t - 20 ms; EKF3 pairs it with the attitude of t - 60 ms: 40 ms early
    delay_samples = int(round(ARDUPILOT_EKF_MAG_DELAY_MS[3] * 1e-3 / dt))
    truth = _paired_cost_deg(sim, delay_samples - k)
    # first order in the 40 ms (a ~2-deg turn at these rates, second-order part ~1 %), the gyro's rate against the
    # attitude's and the lag estimate's own error (10 % of 20 ms is 5 % of 40 ms): 15 % covers them
    assert stated == pytest.approx(truth, rel=0.15), (stated, truth)
    # and it is not the cost of the lag alone, which is half of it here
    assert stated == pytest.approx(2.0 * q.lag_heading_error_deg, rel=0.15)
    residual, cost, delay = ardupilot_residual(q.mag_lag_measured_s, q.lag_heading_error_deg)
    assert delay == 0.060 and residual == pytest.approx(0.040, abs=0.003) and f"{cost:.2f}" in line
    # calibrate's own note (the summary's and the report's) states the same figure as the export file
    note = next(w for w in cal.warnings if "magDelay_ms" in w)
    assert f"which costs {stated:.2f} deg of heading" in note and "EKF3's fixed magDelay_ms, assumed" in note
