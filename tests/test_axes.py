"""Axis mapping to body FRD and the convention checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from compasscal.axes import check_conventions, describe_axes, parse_axes, remap
from compasscal.calibration import Calibration
from compasscal.errors import InputError
from compasscal.heading import compute_heading, wrap180
from compasscal.simulate import simulate
from _support.shared_data import shared_data


@pytest.mark.parametrize("spec, explicit", [
    ("frd", "x,y,z"), ("ned", "x,y,z"), ("FRD", "x,y,z"), (None, "x,y,z"),
    ("flu", "x,-y,-z"), ("nwu", "x,-y,-z"),
    ("enu", "y,x,-z"), ("rfu", "y,x,-z"),
    ("rbd", "-y,x,z"), ("lfd", "y,-x,z"), ("bld", "-x,-y,z"),
    ("x,-y,-z", "x,-y,-z"), ("y,x,-z", "y,x,-z"), (" +y, x , -z ", "y,x,-z"),
])
def test_parse_axes_names_and_explicit(spec, explicit):
    M = parse_axes(spec)
    assert describe_axes(M) == explicit
    assert np.linalg.det(M) == pytest.approx(1.0)
    np.testing.assert_array_equal(M, parse_axes(explicit))


def test_enu_as_body_frame_means_x_right_y_forward_z_up():
    M = parse_axes("enu")
    # a sensor reading along its own x (pointing right) is body +y; its y (forward) is body +x; its z (up) is -z
    np.testing.assert_array_equal(M @ [1, 0, 0], [0, 1, 0])
    np.testing.assert_array_equal(M @ [0, 1, 0], [1, 0, 0])
    np.testing.assert_array_equal(M @ [0, 0, 1], [0, 0, -1])
    # explicit form: body x = sensor y, body y = sensor x, body z = -sensor z
    np.testing.assert_array_equal(parse_axes("y,x,-z") @ [1.0, 2.0, 3.0], [2.0, 1.0, -3.0])


@pytest.mark.parametrize("spec", ["x,y,-z", "rfd", "fld", "-x,-y,-z"])
def test_left_handed_mapping_refused_with_hint(spec):
    with pytest.raises(InputError, match="left-handed.*append '!'"):
        parse_axes(spec)
    M = parse_axes(spec + "!")
    assert np.linalg.det(M) == pytest.approx(-1.0)
    assert np.linalg.det(parse_axes(spec, allow_left_handed=True)) == pytest.approx(-1.0)


@pytest.mark.parametrize("spec", ["xyz", "x,y", "x,x,z", "a,b,c", "ffd", "rud", "x,y,z,w", "up"])
def test_bad_axis_specs(spec):
    with pytest.raises(InputError):
        parse_axes(spec)


def test_parse_axes_matrix_validated():
    np.testing.assert_array_equal(parse_axes(np.diag([1.0, -1.0, -1.0])), np.diag([1.0, -1.0, -1.0]))
    with pytest.raises(InputError, match="orthonormal"):
        parse_axes(np.diag([1.0, 2.0, 1.0]))


def _sensor_recording(rec, mag_spec, accel_spec=None):
    """The recording as a sensor with those axes would log it (inverse of the mapping)."""
    Mm = parse_axes(mag_spec)
    Ma = parse_axes(accel_spec or mag_spec)
    return dataclasses.replace(rec, mag=rec.mag @ Mm, accel_mps2=rec.accel_mps2 @ Ma, gyro_rad_s=rec.gyro_rad_s @ Ma)


def test_remap_round_trip_and_defaults():
    sim = simulate(300, motion="tilt", seed=1)
    rec = sim.recording
    sensor = _sensor_recording(rec, "enu", "flu")
    back = remap(sensor, mag_axes="enu", accel_axes="flu")
    np.testing.assert_allclose(back.mag, rec.mag, atol=1e-12)
    np.testing.assert_allclose(back.accel_mps2, rec.accel_mps2, atol=1e-12)
    np.testing.assert_allclose(back.gyro_rad_s, rec.gyro_rad_s, atol=1e-12)   # gyro follows the accelerometer
    assert back.metadata["axes"] == {"mag": "y,x,-z", "accel": "x,-y,-z"}
    # accel_axes defaults to mag_axes
    same = remap(_sensor_recording(rec, "flu"), mag_axes="flu")
    np.testing.assert_allclose(same.accel_mps2, rec.accel_mps2, atol=1e-12)
    np.testing.assert_allclose(same.mag, rec.mag, atol=1e-12)


def test_heading_of_remapped_sensor_is_right():
    sim = simulate(500, motion="tilt", noise_std=0.0, accel_noise_mps2=0.0, seed=6, max_tilt_deg=30.0)
    sensor = _sensor_recording(sim.recording, "enu")
    cal = sim.truth.calibration()
    table = compute_heading(remap(sensor, mag_axes="enu"), cal)
    assert np.abs(wrap180(table.heading_mag_deg - sim.recording.reference_heading_deg)).max() < 1e-8
    # without the mapping the heading is wrong, and the checks say why
    bad = compute_heading(dataclasses.replace(sensor, mag=sim.recording.mag), cal)  # accel still ENU
    assert np.abs(wrap180(bad.heading_mag_deg - sim.recording.reference_heading_deg)).max() > 10.0
    assert any("--accel-axes" in w for w in bad.warnings)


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
