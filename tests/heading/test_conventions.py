"""Conventions checked against the data (``compasscal.heading.conventions``): gravity up, dip sign, gyro against compass."""

from __future__ import annotations
import dataclasses
import numpy as np
import pytest
from _support.shared_data import shared_data
from compasscal.heading.conventions import check_conventions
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
    warnings_ = check_conventions(rec, cal, expected_inclination_deg=65.0)
    assert any("opposite sign" in w and "--axes" in w for w in warnings_)
    # without the model's inclination the sign cannot be judged
    assert not any("opposite sign" in w for w in check_conventions(rec, cal))


def test_check_conventions_gyro_against_magnetometer():
    rec, cal = _clean(motion="turn", n=2000, turn_deg=720.0, wobble_deg=2.0)
    assert check_conventions(rec, cal, expected_inclination_deg=65.0) == []
    # a mirrored magnetometer (y negated): heading turns the other way, dip unchanged
    mirrored = dataclasses.replace(rec, mag=rec.mag * np.array([1.0, -1.0, 1.0]))
    warnings_ = check_conventions(mirrored, cal, expected_inclination_deg=65.0)
    assert len(warnings_) == 1 and "against the gyro" in warnings_[0]
    # gyro in deg/s read as rad/s
    fast = dataclasses.replace(rec, gyro_rad_s=np.degrees(rec.gyro_rad_s))
    warnings_ = check_conventions(fast, cal)
    assert len(warnings_) == 1 and "57.3" in warnings_[0]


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
    # mirrored magnetometer: caught by the gyro check
    mirrored = dataclasses.replace(rec, mag=rec.mag * np.array([1.0, -1.0, 1.0]))
    cal_m = dataclasses.replace(cal, offset=[cx, -cy, 0.0])
    assert any("against the gyro" in w for w in check_conventions(mirrored, cal_m, expected_inclination_deg=66.4))
