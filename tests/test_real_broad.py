"""Real data: BROAD trials 03 and 02 (myon aktos-t IMU, OptiTrack truth), held-out heading vs motion capture.

Runs benchmarks/eval_broad_heading.py's analysis (calibrate on the first 60 %, heading on the last 40 %) and asserts
what the measurements support (numbers for trial 02: benchmarks/results_broad.md). The rules (the predicted error's
budget, the fit handed out only where the held-back heading criterion prefers it, the gyro-measured rotation) are
pinned on broad_03, a tuning recording of benchmarks/real/manifest.toml recorded the same way (undisturbed slow
rotation); broad_02 is a judging recording: its tests are regression checks of behaviour and of the data's
conventions, not the justification of any threshold. Tolerances are not "measured + margin" but a budget built from
quantities the same run measures independently of the heading comparison:

* pred   -- the calibration's own predicted 1-sigma heading error (tilt30);
* noise  -- magnetometer white noise at rest / horizontal field (successive differences, no mocap), ~2.8 deg/sample;
* align  -- the magnetometer-to-body misalignment the mocap shows (Kabsch, ~0.9 deg), which the product's
            sensor-frame fit cannot correct (it says so in its warning); a tilt of the field by delta moves the
            heading by up to delta * tan(dip), ~2.5 deg here;
* mocap yaw noise (~0.01 deg) is negligible.

The systematic part (1-s moving average of the error: noise / sqrt(71)) must stay within
sqrt(pred^2 + align^2 + noise^2 / n_win), the per-sample RMS within sqrt(that^2 + noise^2), each times 1.25: the
held-out window is ~75 s (broad_02), i.e. ~75 independent 1-s errors, so an RMS estimate has ~1/sqrt(2*75) = 8 % relative
sampling spread; 1.25 is ~3 of those.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

from _support.shared_data import shared_data
from compasscal.pipeline.identity import IDENTITY_HEADING_MIN_GAIN
from compasscal.pipeline.kinematic import KINEMATIC_ROTATION_CHI2

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "eval_broad_heading.py"
MARGIN = 1.25
MOCAP = "mocap pitch/roll (heading_from_rotation)"
ACCEL = "accelerometer (compute_heading)"


#: the tuning trial the rules are pinned on, and the judging trial kept as a regression check
TUNING, JUDGING = "broad/broad_03_undisturbed_slow_rotation_C", "broad_02_undisturbed_slow_rotation_B"


def _analyse(trial: str) -> dict:
    data = shared_data(f"real/{trial}.csv")  # skip (fail under CI) without ../shared/data
    shared_data(f"real/{trial}.ref.csv")
    spec = importlib.util.spec_from_file_location("eval_broad_heading", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.DATA, mod.REF = data, data.with_suffix(".ref.csv")   # the script's trial is broad_02; the protocol is the same
    return mod.analyse()


@pytest.fixture(scope="module")
def analysis():
    return _analyse(JUDGING)


@pytest.fixture(scope="module")
def tuning_analysis():
    return _analyse(TUNING)


def _row(a, cal, tilt):
    return next(r for r in a["rows"] if r["cal"] == cal and r["tilt"] == tilt)


def _budget(a, row):
    c = a["conv"]
    pred = row["pred"]["tilt30"]
    align = math.radians(c["mag_vs_mocap_deg"]) * math.tan(math.radians(c["world_dip_deg"]))
    align_deg = math.degrees(align)
    n_win = row["res"]["all"]["n"] - row["res"]["smoothed"]["n"] + 1
    systematic = math.sqrt(pred ** 2 + align_deg ** 2 + c["heading_noise_deg"] ** 2 / n_win)
    return systematic, math.hypot(systematic, c["heading_noise_deg"])


def test_conventions_quaternion_is_imu_to_enu_and_imu_is_flu(analysis):
    # the data's conventions, found on broad_02 (a regression check: benchmarks/results_broad.md states them)
    c = analysis["conv"]
    good, bad = c["gyro"]["IMU->ENU"], c["gyro"]["ENU->IMU"]
    # the mocap rate agrees with the gyro axis by axis at unit slope (a wrong direction or order cannot)
    assert min(good["corr"]) > 0.95 and max(abs(s - 1) for s in good["slope"]) < 0.05
    assert max(bad["corr"]) < 0.5
    assert c["best_lag_samples"] == 0
    # at rest z reads +g: z up; after remap("flu") the body reads FRD level specific force (0, 0, -g)
    assert c["accel_rest_median_frd"][2] < -9.0
    assert c["gravity_angle_deg"]["q maps IMU->ENU (v_enu = R(q) v_imu)"] < 1.0
    assert c["gravity_angle_xyzw_deg"] > 90.0
    # the maker-calibrated sensors are aligned with the mocap body within a couple of degrees
    assert c["accel_vs_mocap_deg"] < 3.0 and c["mag_vs_mocap_deg"] < 3.0


def test_on_a_tuning_trial_auto_hands_out_a_fit_only_where_the_held_back_criterion_prefers_it(tuning_analysis):
    a = tuning_analysis
    auto = a["cals"]["product auto"]
    check = auto.quality["identity_check"]
    # the held-back heading criterion decides (there is a gyro) and prefers the fit to the maker's calibration ...
    assert check["criterion"] == "held-back heading" and not check["keep_input"]
    assert check["heading_gain"] > IDENTITY_HEADING_MIN_GAIN and auto.model != "identity"
    # ... and the mocap agrees: the fit handed out beats the input as logged on held-out heading
    rms = {cal: _row(a, cal, MOCAP)["res"]["all"]["rms"] for cal in
           ("product auto", "raw (maker-calibrated, identity)", "product full, use_accel=False")}
    assert rms["product auto"] < rms["raw (maker-calibrated, identity)"], rms
    # the gyro-measured mounting rotation is significant here (KINEMATIC_ROTATION_CHI2 was set on this trial), is
    # applied, and helps: auto beats the magnetometer-only full fit of the same samples
    rotation = auto.quality["kinematic_rotation"]
    assert rotation["apply"] and rotation["mahalanobis2"] > KINEMATIC_ROTATION_CHI2 and auto.frame == "accelerometer"
    assert rms["product auto"] < rms["product full, use_accel=False"], rms


def test_product_refuses_the_rotation_and_the_mocap_agrees(analysis):
    # a regression check of behaviour on the judging trial broad_02 (it justifies no threshold)
    auto = analysis["cals"]["product auto"]
    # the joint fit's rotation is refused: a sensor-frame result, and the warning says why
    assert auto.frame == "sensor"
    assert any("rotation is not used" in w for w in auto.warnings)
    check = auto.quality["identity_check"]
    if auto.model == "identity":   # the maker's calibration kept: said with both figures
        assert check["keep_input"] and any("already calibrated" in w for w in auto.warnings)
    else:
        # a fit handed out only where the held-back criterion prefers it to the input, and then it must not cost
        # heading against the mocap: within the tolerance of target (b), 0.1 deg
        assert not check["keep_input"] and check.get("heading_gain", check["gain"]) > check["threshold"]
        raw = _row(analysis, "raw (maker-calibrated, identity)", MOCAP)["res"]["all"]["rms"]
        assert _row(analysis, "product auto", MOCAP)["res"]["all"]["rms"] <= raw + 0.1
    c = analysis["conv"]
    # applying the candidate's rotation would put the magnetometer farther from the accelerometer's frame (as the
    # mocap measures it) than leaving it out
    assert c["full_accel_rotation_vs_mocap_deg"] > c["mag_vs_accel_via_mocap_deg"]


# the rule on the tuning trial; the judging trial's regression check. The full fit without the accelerometer was a
# measured miss on the tuning trial (predicted part plus the mocap-measured alignment 1.2-1.8 deg, held-out smoothed
# RMS 1.9-2.4, > 1.25x). With use_accel=False the dip is not measured, and since stop 34 every dip-dependent part is
# stated at the assumed span's upper end, 75 deg (this trial's dip is ~69 deg: ~1.4x the figure at it), which covers
# it: a conservative statement, not a better estimate of that miss
@pytest.mark.parametrize("trial, cal", [("tuning_analysis", "product auto"), ("analysis", "product auto"),
                                        ("tuning_analysis", "product full, use_accel=False"),
                                        ("analysis", "product full, use_accel=False")])
def test_held_out_heading_vs_mocap_within_budget(request, trial, cal):
    analysis = request.getfixturevalue(trial)
    row = _row(analysis, cal, MOCAP)
    systematic, total = _budget(analysis, row)
    res = row["res"]
    assert res["smoothed"]["rms"] <= MARGIN * systematic, (res["smoothed"], systematic)
    assert res["all"]["rms"] <= MARGIN * total, (res["all"], total)
    # the offset is the mocap frame's north vs magnetic north (the field points this way in the mocap frame),
    # plus what the misalignment can turn
    expected_offset = -analysis["conv"]["world_declination_in_mocap_deg"]
    assert abs(res["offset"] - expected_offset) <= MARGIN * systematic


def test_accelerometer_tilt_dominates_on_this_hand_held_recording(analysis):
    # not quasi-static: with tilt from the accelerometer the error is several times the calibration's
    for cal in ("raw (maker-calibrated, identity)", "product auto"):
        acc, moc = _row(analysis, cal, ACCEL)["res"], _row(analysis, cal, MOCAP)["res"]
        assert acc["all"]["rms"] > 2 * moc["all"]["rms"]
        # ... growing with tilt (tilt error x tan(dip), and the gimbal region), least when nearly level
        assert acc["0-30"]["rms"] < acc["30-60"]["rms"] < acc["60-180"]["rms"]
