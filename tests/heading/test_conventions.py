"""Conventions checked against the data (``compasscal.heading.conventions``): gravity up, dip sign, gyro against compass."""

from __future__ import annotations
import dataclasses
import numpy as np
import pytest
from _support.gyro_sim import SWAP_XY, hand_held
from _support.shared_data import shared_data
from compasscal.core.errors import InputError
from compasscal.heading.conventions import (GYRO_SHARE_MAX, GYRO_TURNED_MIN_DEG, check_conventions,
                                            gyro_disagreement)
from compasscal.pipeline import kinematic
from compasscal.data.calibration import Calibration
from compasscal.simulation import simulate

def _clean(n=1500, **kw):
    """Noise-free, undistorted: identity calibration, so flipping an axis of mag is a pure convention error."""
    kw.setdefault("motion", "tilt")
    sim = simulate(n, noise_std=0.0, accel_noise_mps2=0.0, gyro_noise_rad_s=0.0, offset=np.zeros(3),
                   distortion=np.eye(3), dip_deg=65.0, seed=8, **kw)
    cal = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="truth",
                      frame="accelerometer")
    return sim.recording, cal


def test_check_conventions_clean_recording_has_no_warnings():
    rec, cal = _clean()
    assert check_conventions(rec) == []
    assert check_conventions(rec, cal, expected_inclination_deg=65.0) == []


@pytest.mark.parametrize("flip", [np.array([-1.0, -1.0, -1.0]), np.array([1.0, -1.0, -1.0])])
def test_check_conventions_gravity_pointing_up(flip):
    # all axes negated: the sensor logs gravity instead of specific force; y, z negated: an FLU accelerometer
    rec, _ = _clean()
    rec = dataclasses.replace(rec, accel_mps2=rec.accel_mps2 * flip)
    warnings_ = check_conventions(rec)
    assert len(warnings_) == 1
    assert "--accel-axes" in warnings_[0] and "gravity direction" in warnings_[0]


def test_check_conventions_dip_of_wrong_sign():
    rec, cal = _clean()
    # magnetometer z up while the accelerometer is FRD (a z-up magnetometer, e.g. mapped x,-y,-z)
    rec = dataclasses.replace(rec, mag=rec.mag * np.array([1.0, -1.0, -1.0]))
    # the site's inclination known: every heading would be wrong, refused (referee H1), naming the options
    with pytest.raises(InputError, match="opposite sign") as err:
        check_conventions(rec, cal, expected_inclination_deg=65.0)
    assert "--axes" in str(err.value) and "--accel-sign" in str(err.value)
    # without the model's inclination the sign cannot be judged
    assert not any("opposite sign" in w for w in check_conventions(rec, cal))


@pytest.mark.parametrize("seed", [0, 1])
def test_gyro_agreement_leaves_the_magnetometer_noise(seed):
    """Correct data: what the gyro leaves is the noise-free field's integration floor and, independent of it, the
    angle between two noisy directions (2 sigma / |B| rad RMS: sigma per axis, two axes across each direction, two
    readings); ~3000 pairs: a relative standard error of ~2 %, 5 % is within 3 of them."""
    sim, rec, b = hand_held(seed=seed, gyro_noise_rad_s=0.0, noise_std=0.3)
    floor = kinematic.gyro_agreement(rec, sim.field_body)["residual_deg"]
    figures = kinematic.gyro_agreement(rec, b)
    assert figures["residual_deg"] == pytest.approx(np.hypot(floor, np.degrees(2 * 0.3 / 50.0)), rel=0.05)
    assert figures["share"] < 0.1 * GYRO_SHARE_MAX and figures["turned_deg"] > 5 * GYRO_TURNED_MIN_DEG


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gyro_check_no_false_alarm_with_gyro_noise_and_bias(seed):
    # 0.01 rad/s of gyro noise and a 0.01 rad/s bias (an uncompensated MEMS gyro's worst): 0.6 deg per 1 s pair
    _, rec, b = hand_held(seed=seed, gyro_noise_rad_s=0.01)
    bias = np.random.default_rng(seed).normal(size=3)
    biased = dataclasses.replace(rec, gyro_rad_s=rec.gyro_rad_s + 0.01 * bias / np.linalg.norm(bias))
    assert gyro_disagreement(biased, b) is None
    assert kinematic.gyro_agreement(biased, b)["share"] < 0.2 * GYRO_SHARE_MAX


@pytest.mark.parametrize("mirror", [SWAP_XY, np.diag([1.0, 1.0, -1.0]), np.diag([-1.0, 1.0, 1.0])])
def test_gyro_check_names_the_columns_for_a_mirrored_magnetometer(mirror):
    """mx, my swapped or one axis negated: a reflection, which no rotation (no calibration) undoes; the gyro turns
    the field the other way about the mirrored axes, leaving more than it explains."""
    _, rec, b = hand_held()
    found = gyro_disagreement(rec, b @ mirror.T)
    assert found is not None and "--columns" in found and "mirrored" in found and "--gyro-units" not in found
    assert kinematic.gyro_agreement(rec, b @ mirror.T)["share"] > 2 * GYRO_SHARE_MAX
    rec2, cal = _clean(motion="sphere", n=3000)
    warnings_ = check_conventions(dataclasses.replace(rec2, mag=rec2.mag @ mirror.T), cal)
    assert len(warnings_) == 1 and "mirrored" in warnings_[0]
    with pytest.raises(InputError, match="--columns"):
        check_conventions(dataclasses.replace(rec2, mag=rec2.mag @ mirror.T), cal, refuse_gyro=True)


@pytest.mark.parametrize("factor, fix", [(1 / np.degrees(1.0), "--gyro-units rad/s"),
                                         (np.degrees(1.0), "--gyro-units deg/s")])
def test_gyro_check_names_the_gyro_units(factor, fix):
    """rad/s data read as deg/s (57.3 x too small: the gyro says the body hardly turns) and the reverse."""
    _, rec, b = hand_held()
    wrong = dataclasses.replace(rec, gyro_rad_s=rec.gyro_rad_s * factor)
    found = gyro_disagreement(wrong, b)
    assert found is not None and fix in found and "--columns" not in found
    figures = kinematic.gyro_agreement(wrong, b)
    assert figures["residual_units_deg"] == pytest.approx(kinematic.gyro_agreement(rec, b)["residual_deg"], rel=0.01)


def test_gyro_check_cannot_judge_a_recording_that_hardly_turns():
    """A slow level turn (720 deg in 120 s: ~3 deg of field direction per 1 s pair) is not judged by the share:
    against the magnetometer's noise it would not tell a mirrored axis from a correct one safely."""
    rec, cal = _clean(motion="turn", n=2000, turn_deg=720.0, wobble_deg=2.0)
    mirrored = dataclasses.replace(rec, mag=rec.mag * np.array([1.0, -1.0, 1.0]))
    assert kinematic.gyro_agreement(mirrored, mirrored.mag)["turned_deg"] < GYRO_TURNED_MIN_DEG
    assert gyro_disagreement(mirrored, mirrored.mag) is None
    # there the heading-rate check (the heading turns against the gyro's yaw rate) warns instead
    warnings_ = check_conventions(mirrored, cal)
    assert len(warnings_) == 1 and "against the gyro's yaw rate" in warnings_[0]


def test_vn100_real_log_follows_frd_conventions():
    """The VN-100 car log (FRD body, specific force, gyro z down) raises no convention warning."""
    from compasscal.io import read_recording
    rec = read_recording(shared_data("real/vn100_car_circles_aryaman.csv"), units="gauss")
    assert check_conventions(rec) == []
    # an offset-only horizontal calibration: circle centre of x, y over the turns (algebraic fit), z untouched
    turning = rec.t_s > 66.0
    x, y = rec.mag[turning, 0], rec.mag[turning, 1]
    A = np.column_stack([x, y, np.ones_like(x)])
    cx, cy, _ = np.linalg.lstsq(A, x * x + y * y, rcond=None)[0] / np.array([2.0, 2.0, 1.0])
    cal = Calibration(offset=[cx, cy, 0.0], matrix=np.eye(3), field_strength=0.3, units="gauss", model="test")
    assert check_conventions(rec, cal, expected_inclination_deg=66.4) == []
    # mirrored magnetometer: a car turns too slowly for gyro_disagreement (5.4 deg per 1 s pair): the heading-rate
    # check, its fallback, catches it
    mirrored = dataclasses.replace(rec, mag=rec.mag * np.array([1.0, -1.0, 1.0]))
    cal_m = dataclasses.replace(cal, offset=[cx, -cy, 0.0])
    assert any("against the gyro" in w for w in check_conventions(mirrored, cal_m, expected_inclination_deg=66.4))


def test_gyro_check_does_not_judge_pairs_of_too_few_gyro_steps():
    """A 1 Hz log (3000 rows at 25 Hz, every 25th kept): one gyro step per 1-s pair, whose midpoint-rate integration
    leaves more than GYRO_SHARE_MAX of the turn on correct data; below choice.CHOICE_MIN_PAIR_STEPS the check does
    not judge (it warned "a disturbed field" on such data)."""
    from compasscal.pipeline.choice import CHOICE_MIN_PAIR_STEPS
    _, rec, b = hand_held(duration_s=120.0)
    rows = np.arange(0, len(rec), 25)
    sparse = rec.select(rows)
    figures = kinematic.gyro_agreement(sparse, b[rows])
    assert figures["pair_steps"] < CHOICE_MIN_PAIR_STEPS and figures["share"] > GYRO_SHARE_MAX
    assert not [w for w in check_conventions(sparse, field_body=b[rows]) if "the gyro" in w]
