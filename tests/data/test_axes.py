"""Axis mapping to body FRD and the convention checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from compasscal.data.axes import describe_axes, parse_axes, remap
from compasscal.core.errors import InputError
from compasscal.geometry.attitude import wrap180
from compasscal.heading.table import compute_heading
from compasscal.simulation import simulate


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


