"""What the magnetometer's lag costs heading where the firmware does not remove it (issue 20): predicted from the
recording against the heading error the same lag causes in a simulation with known attitude, part of the predicted
heading error, stated for the exports, and not judged by --max-heading-error."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from compasscal.geometry.heading import heading_from_rotation
from compasscal.pipeline import run_calibration
from compasscal.pipeline.lag import down_in_body, heading_cost_deg
from compasscal.quality.figures import judged_heading_error_deg
from compasscal.simulation import simulate


def _true_cost_deg(sim, k: int) -> float:
    """RMS per sample of the heading error a magnetometer k samples late causes, from the true
    attitude: the reading at t is the field of t - k dt, heading is computed with the attitude at t."""
    b, R, t = sim.field_body, sim.R_body_to_ned, sim.recording.t_s
    now = heading_from_rotation(b[k:], R[k:]).heading_deg
    late = heading_from_rotation(b[:-k], R[k:]).heading_deg
    err = (late - now + 180.0) % 360.0 - 180.0
    return float(np.sqrt(np.mean(err ** 2)))


@pytest.mark.parametrize("seed", [0, 1])
def test_the_lag_cost_matches_the_heading_error_the_lag_causes(seed):
    sim = simulate(6000, motion="sphere", duration_s=60.0, seed=seed, noise_std=0.0)   # 100 Hz, hand-held rates
    rec = sim.recording
    dt = float(rec.t_s[1] - rec.t_s[0])
    k = 2
    truth = _true_cost_deg(sim, k)
    predicted = heading_cost_deg(sim.field_body, rec.gyro_rad_s, rec.accel_mps2, rec.t_s, -k * dt)
    # first order in the lag (2 samples at ~1 rad/s: a 1-deg turn, whose second-order part is ~1 %), and the
    # gyro's finite-difference rate against the attitude's: 10 % covers both
    assert predicted == pytest.approx(truth, rel=0.1), (predicted, truth)
    assert heading_cost_deg(sim.field_body, rec.gyro_rad_s, rec.accel_mps2, rec.t_s, -2 * k * dt) == \
        pytest.approx(2 * predicted)


def test_gravity_is_carried_by_the_gyro_through_linear_accelerations():
    sim = simulate(6000, motion="sphere", duration_s=60.0, seed=3)
    rec = sim.recording
    true_down = sim.R_body_to_ned[:, 2, :]          # the NED down axis in body coordinates: row 3 of R
    rng = np.random.default_rng(0)
    shaken = rec.accel_mps2 + rng.normal(scale=3.0, size=rec.accel_mps2.shape)   # 0.3 g of hand-held jerks
    down = down_in_body(shaken, rec.gyro_rad_s, rec.t_s)
    angle = np.degrees(np.arccos(np.clip(np.sum(down * true_down, axis=1), -1, 1)))
    raw = -shaken / np.linalg.norm(shaken, axis=1, keepdims=True)
    raw_angle = np.degrees(np.arccos(np.clip(np.sum(raw * true_down, axis=1), -1, 1)))
    # a 1-s window of 100 samples averages 0.3 g of white jerks to 0.03 g: ~2 deg; the raw ones are off ~17 deg
    assert np.median(angle) < 0.2 * np.median(raw_angle) and np.median(angle) < 3.0


def _late(rec, k: int):
    return replace(rec, mag=rec.mag[:-k], t_s=rec.t_s[k:], accel_mps2=rec.accel_mps2[k:],
                   gyro_rad_s=rec.gyro_rad_s[k:], reference_heading_deg=None)


def test_a_compensated_lag_still_costs_heading_in_the_prediction_but_is_not_judged():
    sim = simulate(6000, motion="sphere", duration_s=60.0, seed=4)
    run = run_calibration(_late(sim.recording, 3))
    q = run.calibration.quality
    pred = q["predicted_heading_error_deg"]
    assert q["mag_lag_s"] is not None                          # compensated in the fit ...
    assert pred["from_lag"] > 0 and q["lag_heading_error_deg"] == pred["from_lag"]   # ... and costed all the same
    whole = max(pred["level"], pred["tilt30"])
    judged = judged_heading_error_deg(pred)
    assert judged < whole and whole == pytest.approx(np.hypot(judged, pred["from_lag"]))
    assert any("costs" in w and "from_lag" in w for w in run.calibration.warnings)
    # the reading at t is the field of t - 3 dt (``_late``): the advice pairs it with the attitude before t
    advice = [w for w in run.calibration.warnings if "pair each magnetometer reading" in w]
    assert advice and all("attitude at t - " in w for w in advice), advice
    # a limit between the judged figure and the whole one accepts: the lag is stated, not judged
    run_calibration(_late(sim.recording, 3), max_heading_error_deg=0.5 * (judged + whole))


def test_no_lag_costs_nothing():
    sim = simulate(6000, motion="sphere", duration_s=60.0, seed=2)
    pred = run_calibration(sim.recording).calibration.quality["predicted_heading_error_deg"]
    assert pred["from_lag"] == 0.0


def test_a_long_recording_is_costed_on_evenly_spaced_stretches(monkeypatch):
    from compasscal.pipeline import lag
    sim = simulate(6000, motion="sphere", duration_s=60.0, seed=5)
    rec = sim.recording
    whole = heading_cost_deg(sim.field_body, rec.gyro_rad_s, rec.accel_mps2, rec.t_s, -0.02)
    monkeypatch.setattr(lag, "LAG_COST_MAX_SAMPLES", 3000)    # three 10-s stretches of the 60 s
    assert len(lag._chunks(rec.t_s)) == 3
    part = heading_cost_deg(sim.field_body, rec.gyro_rad_s, rec.accel_mps2, rec.t_s, -0.02)
    # the same motion statistics: half the samples estimate the same RMS (the rate is correlated over ~1 s: ~30
    # independent values instead of 60, ~1/sqrt(2*30) = 13 %)
    assert part == pytest.approx(whole, rel=0.3)
