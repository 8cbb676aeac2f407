"""The pipeline's checks of issue 12: yaw-only from what determines the fit, the rotation only when stable and
validated, the misfit reason only when the misfit dominates, the input kept when no fit beats it, the prediction's
parts. Simulated with fixed seeds; a rule is pinned on the tuning recordings of benchmarks/real/manifest.toml (the BROAD
tuning trials from ../shared/data), the judging ones only as regression checks of behaviour."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

try:
    import tomllib
except ModuleNotFoundError:   # Python 3.10: the backport compasscal depends on there
    import tomli as tomllib

from _support.pipeline_helpers import rotation_fails_held_back_check
from compasscal.data.axes import remap
from compasscal.core.errors import FitRefused
from compasscal.estimators import alignment, full_accel
from compasscal.io import read_recording
from compasscal.pipeline import MIN_STATIC_SAMPLES, calibrate, run_calibration
from compasscal.pipeline.attitudes import (YAW_ONLY_CELL_TILT_DEG, YAW_ONLY_TILT_ROTATION_SHARE,
                                           distinct_gravity_tilt_deg, horizontal_rotation_share, is_yaw_only)
from compasscal.pipeline.identity import IDENTITY_HEADING_MIN_GAIN, IDENTITY_MIN_GAIN
from compasscal.pipeline.judge import Verdict, add_model_misfit
from compasscal.pipeline.rotation import ROTATION_STABILITY_CHI2, stability
from compasscal.data.preprocess import quasi_static_mask
from compasscal.data.recording import Recording
from compasscal.simulation import simulate
from compasscal.simulation.driving import simulate_drive
from _support.shared_data import SHARED_DATA, shared_data


def _broad_paths():
    shared_data("real/broad_02_undisturbed_slow_rotation_B.csv")
    return [SHARED_DATA / "real" / "broad_02_undisturbed_slow_rotation_B.csv"] + sorted(
        p for p in (SHARED_DATA / "real" / "broad").glob("broad_*.csv") if not p.name.endswith(".ref.csv"))


def _manifest() -> dict[str, list[str]]:
    with open(Path(__file__).resolve().parents[2] / "benchmarks" / "real" / "manifest.toml", "rb") as fh:
        return tomllib.load(fh)["recordings"]


def _shares(paths) -> dict[str, float]:
    out = {}
    for path in paths:
        rec = remap(read_recording(path, units="uT"), "flu")
        out[path.name[:8]] = horizontal_rotation_share(rec.accel_mps2, rec.gyro_rad_s)
    return out


# ---------------------------------------------------------------------------------------------------- yaw-only
def test_the_yaw_only_share_lies_between_a_simulated_drive_and_every_hand_held_tuning_trial():
    # the rule, on what it was set on (benchmarks/real/manifest.toml): the tuning set's hand-held BROAD trials, and
    # a simulated car (circles both ways and a town drive: centripetal acceleration, road grade, body roll)
    tuning = set(_manifest()["tuning"])
    shares = _shares(p for p in _broad_paths() if p.name[:8] in tuning)
    assert len(shares) == sum(name.startswith("broad_") for name in tuning)
    drive = simulate_drive(seed=0).recording
    drive_share = horizontal_rotation_share(drive.accel_mps2, drive.gyro_rad_s)
    assert min(shares.values()) > YAW_ONLY_TILT_ROTATION_SHARE > drive_share, (shares, drive_share)


def test_judging_recordings_keep_their_yaw_only_verdicts():
    # a regression check of behaviour on the judging set (it justifies nothing): every judging BROAD trial is
    # hand-held, the VN-100 car circles, and calibrate refuses the car as yaw-only
    judging = set(_manifest()["judging"])
    shares = _shares(p for p in _broad_paths() if p.name[:8] in judging)
    car = read_recording(shared_data("real/vn100_car_circles_aryaman.csv"), units="gauss")
    car_share = horizontal_rotation_share(car.accel_mps2, car.gyro_rad_s)
    assert len(shares) == sum(name.startswith("broad_") for name in judging)
    assert min(shares.values()) > YAW_ONLY_TILT_ROTATION_SHARE > car_share, (shares, car_share)
    yaw_only, why = is_yaw_only(car, quasi_static_mask(car), MIN_STATIC_SAMPLES)
    assert yaw_only and "horizontal axes" in why
    with pytest.raises(FitRefused, match="yaw-only"):
        calibrate(car)


def test_a_long_rest_counts_once_without_a_gyro():
    # a full-sphere recording, then 20x as many samples at rest in one pose: the distinct gravity cells decide
    sim = simulate(1500, motion="sphere", seed=31)
    rec = sim.recording
    rest = np.repeat(rec.select(np.arange(len(rec)) == 0).mag, 30000, axis=0)
    accel = np.vstack([rec.accel_mps2, np.repeat(rec.accel_mps2[:1], 30000, axis=0)])
    long_rest = Recording(mag=np.vstack([rec.mag, rest]), units=rec.units, accel_mps2=accel)
    static = quasi_static_mask(long_rest)
    tilt, n_cells = distinct_gravity_tilt_deg(long_rest.accel_mps2[static])
    assert n_cells > 50 and tilt > YAW_ONLY_CELL_TILT_DEG
    assert not is_yaw_only(long_rest, static, MIN_STATIC_SAMPLES)[0]
    turn = simulate(1000, motion="turn", wobble_deg=2.0, seed=2).recording
    no_gyro = replace(turn, gyro_rad_s=None)
    assert is_yaw_only(no_gyro, quasi_static_mask(no_gyro), MIN_STATIC_SAMPLES)[0]


# ---------------------------------------------------------------------------------------------------- rotation
def test_rotation_stability_is_chi2_of_two_fits_and_a_perturbed_train_fit_fails_it():
    sim = simulate(3000, motion="sphere", misalignment_deg=1.5, seed=32)
    rec = sim.recording
    static = quasi_static_mask(rec)
    accel = np.where(static[:, None], rec.accel_mps2, np.nan)
    every = full_accel.fit(rec.mag, accel=accel)
    hold = alignment.holdout_dip_std(rec.mag, accel)
    same = stability(hold["fit_with_rotation"], every)
    assert same["mahalanobis2"] < ROTATION_STABILITY_CHI2   # simulated: one rotation, the fits agree
    tilted = hold["fit_with_rotation"]
    # 10 sigma of the rotation about body x: far outside the chi2 (3 dof) 99 % point
    sigma = np.sqrt(np.diag(tilted.covariance)[3:]).max()
    angle = 10 * sigma * 2
    R = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    moved = replace(tilted, matrix=R @ tilted.matrix)
    assert stability(moved, every)["mahalanobis2"] > ROTATION_STABILITY_CHI2


def test_rotation_is_validated_also_when_the_magnetometer_only_fit_is_refused(monkeypatch):
    # tilt-limited to 15 deg: the magnetometer-only full fit is refused for its precision, the joint fit is not
    sim = simulate(1000, motion="tilt", max_tilt_deg=15.0, misalignment_deg=1.0, seed=13)
    run = run_calibration(sim.recording, max_heading_error_deg=1.0)
    assert run.calibration.model == "full-accel" and run.calibration.quality["candidates"]["full"]["refused"]
    assert run.calibration.quality["rotation_check"]["supported"]
    rotation_fails_held_back_check(monkeypatch)
    # the rotation that fails the held-back check is not used although nothing else is left, and the refusal says so
    with pytest.raises(FitRefused, match="full-accel: its magnetometer-to-accelerometer rotation is not used: on "
                                         "held-back samples"):
        calibrate(sim.recording, max_heading_error_deg=1.0)


# ---------------------------------------------------------------------------------------------------- misfit
def _verdict(rms, problems=(), n=None, level=0.5):
    q = {"radial_rms": rms, "condition_number": 1.0, "determinant": 1.0,
         "predicted_heading_error_deg": {"level": level, "tilt30": level, "level_from_parameters": level,
                                         "tilt30_from_parameters": level}}
    return Verdict(list(problems), q)


class _Fit:
    def __init__(self, n_params):
        self.n_params, self.field_strength = n_params, 50.0


def test_misfit_reason_needs_a_sound_reference_and_a_dominant_misfit():
    imprecise = "the data determine it too poorly: predicted heading error 5 deg > 1 deg"
    # the reference was refused as implausible: it judges nothing, the parameter reason stays
    verdicts = {"full-accel": _verdict(1.2, ["implausible field strength 12.1 uT"]),
                "full": _verdict(1.1, [imprecise], level=5.0)}
    add_model_misfit({"full-accel": _Fit(13), "full": _Fit(9)}, verdicts, 1.0, {})
    assert verdicts["full"].problems == [imprecise]
    # an imprecise but sound reference measures what a sphere leaves out: 0.5 uT excess of 50 uT is ~0.8 deg
    # (below the threshold, not dominant): a sphere refused for its parameters keeps that reason ...
    verdicts = {"full": _verdict(0.3, [imprecise]), "sphere": _verdict(np.hypot(0.3, 0.5), [imprecise], level=3.0)}
    add_model_misfit({"full": _Fit(9), "sphere": _Fit(4)}, verdicts, 1.0, {})
    assert verdicts["sphere"].problems == [imprecise]
    misfit = verdicts["sphere"].quality["predicted_heading_error_deg"]["from_model_misfit"]
    assert misfit == pytest.approx(np.degrees(np.sqrt(2) * 0.5 / 50.0))
    # ... while a misfit above the threshold and above the parameter part becomes the reason
    verdicts = {"full": _verdict(0.3, [imprecise]), "sphere": _verdict(np.hypot(0.3, 2.0), [imprecise], level=0.5)}
    add_model_misfit({"full": _Fit(9), "sphere": _Fit(4)}, verdicts, 1.0, {})
    assert len(verdicts["sphere"].problems) == 1 and "cannot represent" in verdicts["sphere"].problems[0]


def test_auto_refusal_names_the_missing_orientations():
    sim = simulate(1000, motion="tilt", max_tilt_deg=20.0, seed=5)
    rec = sim.recording
    with pytest.raises(FitRefused, match=r"no model is supported.*\(missing: "):
        calibrate(Recording(mag=rec.mag, units=rec.units, t_s=rec.t_s), field_strength=50.0,
                  max_heading_error_deg=0.05)


# ---------------------------------------------------------------------------------------------------- identity
def test_input_already_calibrated_is_returned_unchanged_and_a_distorted_one_is_not():
    # the truth applied: what is left is white noise, and a fit's extra parameters cannot beat the identity
    sim = simulate(3000, motion="sphere", noise_std=0.3, seed=34)
    rec = sim.recording
    calibrated = replace(rec, mag=sim.truth.calibration().apply(rec.mag))
    run = run_calibration(calibrated)
    check = run.calibration.quality["identity_check"]
    # with a gyro the held-back heading criterion decides (tests/pipeline/test_pipeline_choice.py), else the scatter
    assert check["threshold"] == (IDENTITY_HEADING_MIN_GAIN if "heading_gain" in check else IDENTITY_MIN_GAIN)
    if check["keep_input"]:
        assert run.calibration.model == "identity" and np.allclose(run.calibration.matrix, np.eye(3))
        assert any("already calibrated" in w for w in run.calibration.warnings)
    else:  # the fit may win by noise; then only by a noise-sized margin
        assert check["scatter_identity_pct"] - check["scatter_fit_pct"] < 0.05
    raw = run_calibration(rec).calibration
    assert raw.model != "identity" and not raw.quality["identity_check"]["keep_input"]
    assert raw.quality["identity_check"]["scatter_fit_pct"] < 0.2 * raw.quality["identity_check"][
        "scatter_identity_pct"]
    # the model asked for by name is what is handed out
    assert "identity_check" not in calibrate(calibrated, model="full").quality


# ---------------------------------------------------------------------------------------------------- prediction
def test_prediction_states_the_assumed_rotation_apart_from_what_it_predicts():
    sim = simulate(2000, motion="sphere", seed=35)
    rec = sim.recording
    sensor = calibrate(rec, model="full")
    pred = sensor.quality["predicted_heading_error_deg"]
    # the unknown rotation (1 deg prior) is assumed: stated apart, never in the predicted figure or the limit
    assert pred["level_from_parameters"] <= pred["level"] < 0.2 < 1.0 < pred["assumed"]["level"]
    assert pred["assumed"]["misalignment_prior_deg"] == 1.0
    joint = calibrate(rec, model="full-accel")
    jp = joint.quality["predicted_heading_error_deg"]
    assert "assumed" not in jp and jp["level"] < 0.2
    # no gyro: the timing cannot be measured and the prediction says so
    no_gyro = calibrate(replace(rec, gyro_rad_s=None))
    assert no_gyro.quality["predicted_heading_error_deg"]["unpredicted"]
    assert any("leaves out the magnetometer's timing" in w for w in no_gyro.warnings)


def test_an_accelerometer_logging_the_gravity_direction_is_named_without_a_location():
    """Issue 13: gravity instead of specific force cannot be proved without a location, but a recording that rests
    mostly "upside down" is the sign: the calibration warns and names --accel-sign."""
    import dataclasses

    from compasscal.pipeline import run_calibration
    from compasscal.simulation import simulate

    rec = simulate(1500, motion="tilt", max_tilt_deg=20, seed=3).recording
    clean = run_calibration(rec).calibration.warnings
    flipped = run_calibration(dataclasses.replace(rec, accel_mps2=-rec.accel_mps2)).calibration.warnings
    assert not any("gravity direction" in w for w in clean)
    assert any("gravity direction" in w and "--accel-sign gravity" in w for w in flipped)
