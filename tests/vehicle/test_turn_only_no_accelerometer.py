"""Turn-only without an accelerometer (issue 20, a survey aircraft's fluxgate): the sensor's z axis taken as the
vertical is an input the recording cannot check, so its term is assumed (stated apart, with how to measure it, not
judged); a level turn is accepted on what the recording tells; a banked or rolling turn is refused naming what works
(the vehicle's attitude and ``compasscal flight``), not ``calibrate``, which refuses such a turn's coverage.

Known truth: a sensor turned five times about the vertical at 10 Hz (optionally banked, rolling or mounted tilted),
hard and soft iron from a fixed seed, 0.1 uT of white noise, the field model's field at the site."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.core.errors import FitRefused
from compasscal.core.limits import ASSUMED_LEVEL_STD_RAD
from compasscal.data.recording import Recording
from compasscal.geometry.heading import tilt_compensated_heading
from compasscal.vehicle import methods, steps
from compasscal.vehicle.common import wmm
from compasscal.vehicle.prediction import prediction_lines, vehicle_prediction

SITE = methods.Site(45.0, 10.0, 0.0, "2026-06-01")
NOISE_UT = 0.1


def _turn(seed: int, roll_deg=0.0, mount_deg=(0.0, 0.0), coupling=True):
    """(recording without accelerometer, heading truth deg, roll deg, pitch deg, noise-free readings): 600 s at
    10 Hz turning 3 deg/s; ``roll_deg`` a constant or an array (bank), ``mount_deg`` the sensor's (roll, pitch)
    on the vehicle."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 600.0, 0.1)
    yaw = 3.0 * t
    roll = np.broadcast_to(np.asarray(roll_deg, dtype=float), t.shape) + mount_deg[0]
    pitch = np.full_like(t, mount_deg[1])
    rot = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]), degrees=True)
    f = wmm(SITE)
    b_ned = np.array([f["horizontal_nT"], 0.0, f["down_nT"]]) / 1000.0     # yaw from magnetic north
    A = np.diag([1.05, 0.97, 1.02])
    if coupling:
        A += np.array([[0.0, 0.02, -0.01], [0.02, 0.0, 0.03], [-0.01, 0.03, 0.0]])
    clean = rot.inv().apply(b_ned) @ A.T + np.array([12.0, -7.0, 5.0])
    rec = Recording(mag=clean + rng.normal(0.0, NOISE_UT, clean.shape), units="uT", t_s=t)
    return rec, yaw % 360.0, roll, pitch, clean


def _fit(rec):
    return methods.turn_only(steps.prepare("turn", rec), SITE)


@pytest.fixture(scope="module")
def flat():
    rec, yaw, roll, pitch, clean = _turn(seed=2, coupling=False)
    return _fit(rec), yaw, roll, pitch, clean


def _heading_error_deg(r, clean, yaw, roll, pitch) -> np.ndarray:
    b = (clean - r.offset) @ np.asarray(r.matrix).T
    h = tilt_compensated_heading(b, pitch, roll).heading_deg
    return (h - yaw + 180.0) % 360.0 - 180.0


def test_the_assumed_level_frame_is_assumed_not_predicted(flat):
    r, *_ = flat
    assert r.quality["gravity_mode"] == "assumed level"
    for axis in "xy":
        t = r.terms[f"level_frame_{axis}"]
        assert t["kind"] == "assumed"
        assert "no accelerometer" in t["term"] and "accelerometer" in t["how_to_measure"]
        assert "compasscal flight" in t["how_to_measure"]
    # no sample measures a tilt without an accelerometer: no "measured" tilt term stands for the assumed frame
    assert not any(k.startswith("vehicle_tilt") for k in r.terms)
    pred = vehicle_prediction(r)
    assert "level_from_level_frame" not in pred
    names = {t["name"] for t in pred["assumed"]["terms"]}
    assert {"level_frame_x", "level_frame_y"} <= names
    # each axis's cost at level: a frame tilted by s moves the horizontal centre by Z s, a heading error of
    # tan(I) s at worst (the readings' plane of a sensor without coupling lies within the noise of level: s = 2 deg)
    each = {t["name"]: t["level"] for t in pred["assumed"]["terms"]}
    expected = math.degrees(math.tan(math.radians(r.dip_deg)) * ASSUMED_LEVEL_STD_RAD)
    for axis in "xy":
        assert each[f"level_frame_{axis}"] == pytest.approx(expected, rel=0.05)
    text = "\n".join(prediction_lines(pred, 2.5))
    assert "assumed: the level frame about its x axis" in text
    assert "the level frame and tilt measured from the samples" not in text


def test_a_level_turn_without_accelerometer_is_judged_on_what_it_tells(flat):
    r, yaw, roll, pitch, clean = flat
    pred = vehicle_prediction(r)
    # the predicted part: the fit's parameters, from 0.1 uT of noise over 6000 samples (~0.01 deg), far below the
    # limit: accepted, where the assumed frame's 3.7 deg per axis was counted as measured before
    assert pred["level"] < 0.05
    assert pred["assumed"]["level"] > 10 * pred["level"]
    # the realised error of the calibration itself (noise-free readings, the true attitude) within target (c)'s 2x
    e = _heading_error_deg(r, clean, yaw, roll, pitch)
    assert math.sqrt(np.mean(e ** 2)) <= 2.0 * pred["level"], (math.sqrt(np.mean(e ** 2)), pred["level"])


def test_a_tilted_mount_is_what_the_assumed_term_states():
    # the sensor mounted 3 deg off level: the recording cannot tell it from soft iron, so it stays assumed; the
    # readings' plane widens the term to its own tilt, and the realised error stays within it
    rec, yaw, roll, pitch, clean = _turn(seed=5, mount_deg=(2.0, -2.2), coupling=False)
    r = _fit(rec)
    tilt = math.hypot(2.0, 2.2)
    assert r.quality["gravity_info"]["readings_plane_offset_deg"] == pytest.approx(tilt, abs=0.2)
    assert math.degrees(r.terms["level_frame_x"]["size"]) == pytest.approx(tilt, abs=0.2)
    pred = vehicle_prediction(r)
    e = _heading_error_deg(r, clean, yaw, roll, pitch)
    assert np.max(np.abs(e)) > 20 * pred["level"]            # what the prediction from the recording cannot see
    assert np.max(np.abs(e)) <= pred["assumed"]["level"]     # ... and the assumed term states


@pytest.mark.parametrize("roll", ["banked", "rolling"])
def test_a_banked_or_rolling_turn_names_what_works(roll):
    t = np.arange(0.0, 600.0, 0.1)
    roll_deg = 25.0 if roll == "banked" else 25.0 * np.sin(2 * math.pi * t / 37.0)
    rec, *_ = _turn(seed=1, roll_deg=roll_deg)
    with pytest.raises(FitRefused) as exc:
        _fit(rec)
    msg = str(exc.value)
    # calibrate refuses such a turn's coverage and names turn-only: turn-only must not name calibrate back
    assert "compasscal flight" in msg and "roll, pitch, yaw" in msg
    assert "compasscal calibrate" not in msg
    if roll == "banked":
        assert "25 deg from the sensor's x-y plane" in msg


def _sparse_roll(t: np.ndarray) -> np.ndarray:
    """Brief banks of up to 25 deg, one in every 200 s (about a tenth of the samples), level in between."""
    return 25.0 * np.sin(2 * math.pi * t / 20.0) * (np.sin(2 * math.pi * t / 200.0) > 0.95)


@pytest.mark.parametrize("seed", [0, 3])
def test_brief_banks_are_left_out_and_the_level_parts_fitted(seed):
    t = np.arange(0.0, 600.0, 0.1)
    roll = _sparse_roll(t)
    rec, yaw, roll, pitch, clean = _turn(seed=seed, roll_deg=roll)
    r = _fit(rec)
    out = r.quality["gravity_info"]["level_part_samples_left_out"]
    banked = int(np.sum(np.abs(roll) > 1.0))
    # the banks leave the ellipse and are left out; a sample of the bank's first or last degree stays on it
    assert 0.8 * banked <= out <= np.sum(roll != 0.0), (out, banked)
    assert any("left out of the fit" in w for w in r.warnings)
    pred = vehicle_prediction(r)
    assert pred["level"] < 2.5                                   # accepted at the default limit
    level = np.abs(roll) < 1e-9
    e = _heading_error_deg(r, clean[level], yaw[level], roll[level], pitch[level])
    assert math.sqrt(np.mean(e ** 2)) <= 2.0 * pred["level"], (math.sqrt(np.mean(e ** 2)), pred["level"])


def test_a_level_turn_keeps_every_sample(flat):
    r, *_ = flat
    # Gaussian noise alone has no heavy tails: nothing is left out
    assert "level_part_samples_left_out" not in r.quality["gravity_info"]
    assert not any("left out of the fit" in w for w in r.warnings)
