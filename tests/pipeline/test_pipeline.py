"""The pipeline: model choice, refusals with reasons, and honest quality figures."""

import numpy as np
import pytest

from _support.pipeline_helpers import rotation_fails_held_back_check
from compasscal.core.errors import FitRefused, InputError
from compasscal.pipeline import MAX_CONDITION_NUMBER, calibrate, run_calibration
from compasscal.pipeline.prediction import MISALIGNMENT_PRIOR_DEG
from compasscal.data.recording import Recording
from compasscal.simulation import scenario, simulate
from _support.shared_data import shared_data


def mag_only(sim):
    rec = sim.recording
    return Recording(mag=rec.mag, units=rec.units, t_s=rec.t_s, source=rec.source)


def test_full_sphere_auto_recovers_truth_within_its_own_uncertainty():
    sim = simulate(2000, motion="sphere", noise_std=0.3, seed=3)
    cal = calibrate(mag_only(sim), field_strength=50.0)
    assert cal.model == "full"
    err = cal.offset - sim.truth.offset
    # offset within 4 of its own predicted standard deviations on every axis (a false alarm rate ~2e-4)
    assert np.all(np.abs(err) < 4 * cal.offset_std), (err, cal.offset_std)
    q = cal.quality
    assert q["field_coverage_pct"] > 90
    pred = q["predicted_heading_error_deg"]
    assert pred["level_from_parameters"] < 0.2
    # the mag-to-body rotation a sensor-frame fit cannot see is stated apart, as assumed: a small rotation e moves
    # the heading by e_down + tan(dip) e_north, so per axis prior the worst is between prior and prior (1 + tan dip)
    prior, tan_dip = MISALIGNMENT_PRIOR_DEG, np.tan(np.radians(pred["dip_deg"]))
    assumed = pred["assumed"]
    assert prior <= assumed["level"] <= prior * (1 + tan_dip)
    assert assumed["level_with_assumed"] >= assumed["level"] > pred["level"] >= pred["level_from_parameters"]
    assert "accelerometer" in assumed["how_to_measure"]
    assert 0.2 < q["noise_std"] < 0.4
    assert any("rotation between magnetometer and body" in w for w in cal.warnings)


def test_auto_prefers_simpler_model_when_distortion_is_only_an_offset():
    sim = simulate(1500, motion="sphere", distortion=np.eye(3), noise_std=0.3, seed=4)
    cal = calibrate(mag_only(sim), field_strength=50.0)
    assert cal.model == "sphere"
    assert "full" in cal.quality["candidates"]


def test_paper_scenario_in_counts():
    sim = scenario("paper", seed=1)
    cal = calibrate(mag_only(sim), model="axis")
    assert np.all(np.abs(cal.offset - np.array([18.5, 18.0, -43.5])) < 4 * cal.offset_std + 1e-9)


def test_too_few_samples_refused():
    sim = simulate(13, motion="sphere", seed=1)   # the full model's 9 parameters need 14 (pipeline.samples)
    with pytest.raises(FitRefused, match="only 13 usable samples; the full model needs at least 14"):
        calibrate(mag_only(sim), model="full")


def test_yaw_only_turn_refused_with_vehicle_hint():
    sim = simulate(1000, motion="turn", wobble_deg=2.0, seed=2)
    with pytest.raises(FitRefused, match="yaw-only turn.*compasscal vehicle"):
        calibrate(sim.recording)
    with pytest.raises(FitRefused, match="yaw-only"):
        calibrate(mag_only(sim))


def test_tilt_limited_without_accel_full_model_refused_and_auto_falls_back():
    # little soft iron: the offset is what these data determine; the full fit, refused within 1 deg for its
    # precision, bounds the iron the sphere leaves out (judge.add_unresolved_iron: 1.9 deg), so within 1 deg
    # nothing is accepted and the refusal says why; at the default threshold auto accepts a simpler model
    sim = simulate(1000, motion="tilt", max_tilt_deg=20.0, soft_iron=0.005, nonorthogonality_deg=0.2, seed=5)
    with pytest.raises(FitRefused, match="model full"):
        calibrate(mag_only(sim), model="full", field_strength=50.0, max_heading_error_deg=1.0)
    with pytest.raises(FitRefused, match="sphere: these data bound the iron the sphere model leaves out too poorly"):
        calibrate(mag_only(sim), field_strength=50.0, max_heading_error_deg=1.0)
    # at 2.5 deg (the former default; the default 3 accepts it) the axis model auto chooses is refused: the dip is
    # not measured (no accelerometer), so its tilted figure is judged at the assumed span's upper end, 75 deg (2.72
    # deg; 1.59 at 60), and the refusal says so (pipeline.assumed_dip); allowing that, auto accepts a simpler model
    with pytest.raises(FitRefused, match="the dip is not measured, so it is judged at 75 deg"):
        calibrate(mag_only(sim), field_strength=50.0, max_heading_error_deg=2.5)
    cal = calibrate(mag_only(sim), field_strength=50.0)  # the default 3 deg: whatever the data determine
    assert cal.model in ("sphere", "axis")
    assert any("auto: full model not used" in w for w in cal.warnings)


def test_tilt_limited_without_accel_and_real_soft_iron_is_refused():
    # +-5 % soft iron that a tilt-limited recording cannot determine: no model reaches 1 deg, and auto says so
    sim = simulate(1000, motion="tilt", max_tilt_deg=20.0, seed=5)
    with pytest.raises(FitRefused, match="no model is supported"):
        calibrate(mag_only(sim), field_strength=50.0, max_heading_error_deg=1.0)


def test_max_heading_error_threshold_is_applied():
    sim = simulate(200, motion="sphere", noise_std=2.0, seed=6)
    with pytest.raises(FitRefused, match="predicted heading error"):
        calibrate(mag_only(sim), model="full", field_strength=50.0, max_heading_error_deg=0.05)


def test_implausible_field_strength_for_physical_units():
    sim = simulate(1000, motion="sphere", field_strength=500.0, hard_iron=100, noise_std=1.0, seed=7)
    with pytest.raises(FitRefused, match=r"implausible field strength 5\d\d.\d uT.*check --units"):
        calibrate(mag_only(sim), model="sphere")


def test_nan_rows_dropped_and_counted():
    sim = simulate(1000, motion="sphere", distortion=np.eye(3), seed=8)
    mag = sim.recording.mag.copy()
    mag[::50] = np.nan
    cal = calibrate(Recording(mag=mag, units="uT"), model="sphere")
    assert cal.quality["dropped"] == {"nan_or_inf": 20}
    assert cal.quality["n_samples"] == 980


def test_degenerate_matrix_never_handed_out(monkeypatch):
    from compasscal.estimators import full

    real_fit = full.fit

    def collapsed(*args, **kwargs):
        fit = real_fit(*args, **kwargs)
        fit.matrix = np.diag([1.0, 1.0, 1e-9])
        return fit

    monkeypatch.setattr(full, "fit", collapsed)
    sim = simulate(1000, motion="sphere", seed=9)
    with pytest.raises(FitRefused, match="near-singular"):
        calibrate(mag_only(sim), model="full")
    assert MAX_CONDITION_NUMBER < 1e9


def test_run_exposes_cleaned_recording_and_candidates():
    sim = simulate(800, motion="sphere", seed=10)
    run = run_calibration(mag_only(sim), model="auto")
    assert len(run.recording) == 800
    assert set(run.candidates) >= {"full", "axis", "sphere"}
    assert run.calibration.covariance.shape == (12, 12)


def test_accelerometer_recovers_the_mag_to_body_rotation():
    sim = simulate(2000, motion="sphere", misalignment_deg=1.5, noise_std=0.3, seed=11)
    cal = calibrate(sim.recording, field_strength=50.0)
    assert cal.model == "full-accel" and cal.frame == "accelerometer"
    err = cal.matrix - sim.truth.matrix
    assert np.all(np.abs(err) < 5 * cal.matrix_std), (err, cal.matrix_std)
    assert cal.quality["rotation_check"]["holdout"]["improves"]


def test_rotation_not_validated_on_held_back_samples_falls_back(monkeypatch):
    rotation_fails_held_back_check(monkeypatch)
    sim = simulate(1500, motion="sphere", misalignment_deg=1.0, seed=12)
    cal = calibrate(sim.recording)
    assert cal.model == "full" and not cal.quality["rotation_check"]["supported"]
    assert any("rotation is not used: on held-back samples" in w for w in cal.warnings)
    # the joint rotation is not used; what turns W into the body frame, if anything, is the gyro's measure of it
    assert cal.frame == ("accelerometer" if cal.quality["kinematic_rotation"]["apply"] else "sensor")


def test_tilt_limited_with_accelerometer_is_solvable():
    sim = simulate(1000, motion="tilt", max_tilt_deg=20.0, noise_std=0.3, seed=13)
    cal = calibrate(sim.recording, field_strength=50.0)
    assert cal.model == "full-accel"
    err = cal.offset - sim.truth.offset
    assert np.all(np.abs(err) < 4 * cal.offset_std), (err, cal.offset_std)


def test_car_driven_in_circles_is_recognised_as_yaw_only():
    from compasscal.io import read_csv

    rec = read_csv(shared_data("real/vn100_car_circles_aryaman.csv"), units="gauss")
    with pytest.raises(FitRefused, match="yaw-only"):
        calibrate(rec)


def test_simpler_model_pays_for_the_distortion_it_cannot_represent():
    sim = simulate(2000, motion="sphere", soft_iron=0.10, noise_std=0.3, seed=14)
    run = run_calibration(mag_only(sim), field_strength=50.0)
    assert run.calibration.model == "full"
    assert "cannot represent" in run.calibration.quality["candidates"]["sphere"]["refused"][0]
    with pytest.raises(FitRefused, match="cannot represent the distortion"):
        calibrate(mag_only(sim), model="sphere", field_strength=50.0)


def test_fallback_says_what_is_not_determined():
    # +-5 % soft iron on a tilt-limited recording: the sphere fit auto fell back to stated 0.75 deg for 4.3 deg
    # realised; the full fit (refused for coverage) bounds what it leaves out, and the sphere is refused for it
    sim = simulate(1000, motion="tilt", max_tilt_deg=20.0, misalignment_deg=1.5, seed=1)
    with pytest.raises(FitRefused, match="sphere: these data bound the iron the sphere model leaves out too poorly"):
        calibrate(mag_only(sim), field_strength=50.0)


@pytest.mark.parametrize("value, units, message", [
    (-1.0, "uT", "positive"), (0.0, "uT", "positive"), (float("nan"), "uT", "positive"),
    (50.0, "gauss", "5000 uT, outside"),
])
def test_field_strength_is_validated(value, units, message):
    sim = simulate(500, motion="sphere", seed=15)
    rec = Recording(mag=sim.recording.mag, units=units)
    with pytest.raises(InputError, match=message):
        calibrate(rec, field_strength=value)


def test_max_heading_error_must_be_a_number():
    sim = simulate(500, motion="sphere", seed=16)
    with pytest.raises(InputError, match="max-heading-error"):
        calibrate(mag_only(sim), max_heading_error_deg=float("nan"))


def test_wobbling_turn_without_accelerometer_is_yaw_only():
    sim = simulate(1000, motion="turn", wobble_deg=4.0, seed=17)
    with pytest.raises(FitRefused, match="yaw-only"):
        calibrate(mag_only(sim))


def test_progress_is_reported_monotonically_up_to_one():
    seen = []
    sim = simulate(1000, motion="sphere", seed=18)
    calibrate(sim.recording, progress=seen.append)
    assert seen and seen[-1] == 1.0
    assert all(0.0 <= a <= b <= 1.0 for a, b in zip(seen, seen[1:]))


def test_inverted_magnetometer_axis_is_flagged():
    sim = simulate(1500, motion="sphere", seed=19)
    rec = sim.recording
    mirrored = Recording(mag=rec.mag * [1.0, 1.0, -1.0], units=rec.units, accel_mps2=rec.accel_mps2,
                         gyro_rad_s=rec.gyro_rad_s)
    cal = calibrate(mirrored)
    # a mirrored axis fits as a rotation near 180 deg with the dip reversed: it must not pass silently
    assert cal.frame == "accelerometer" and cal.quality["rotation_deg"] > 150
    # the joint fit keeps W proper: the mirror shows as a ~180 deg rotation with the dip reversed, which only the
    # site's inclination can tell from an upside-down mount; the note says so and names the options
    assert not cal.quality["mounting"]["reflection"] and cal.quality["mounting"]["nearest_orientation"] != 0
    assert cal.quality["dip_deg"] < 0 < sim.truth.dip_deg
    assert any("dip's sign reversed" in w and "--axes" in w and "--accel-sign" in w for w in cal.warnings)


def test_full_accel_without_quasi_static_samples_refused():
    sim = simulate(500, motion="sphere", seed=20)
    with pytest.raises(FitRefused, match="needs an accelerometer"):
        calibrate(mag_only(sim), model="full-accel")
    with pytest.raises(FitRefused, match="--no-accel"):
        calibrate(sim.recording, model="full-accel", use_accel=False)
    shaking = np.random.default_rng(0).normal(scale=3.0, size=sim.recording.accel_mps2.shape)  # never at rest
    moving = Recording(mag=sim.recording.mag, units="uT", accel_mps2=sim.recording.accel_mps2 + shaking)
    with pytest.raises(FitRefused, match="quasi-static"):
        calibrate(moving, model="full-accel")


def test_full_accel_asked_for_by_name_is_still_checked(monkeypatch):
    rotation_fails_held_back_check(monkeypatch)
    cal = calibrate(simulate(1500, motion="sphere", seed=21).recording, model="full-accel")
    assert cal.model == "full-accel"
    assert any("does not hold up" in w for w in cal.warnings)
