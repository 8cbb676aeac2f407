"""compasscal.geometry.orientations: the shared rotation enum, the nearest entry, reflections and the heading cost."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.geometry.orientations import (ORIENTATIONS, classify_matrix, nearest_orientation, orientation_matrix,
                                     rotation_heading_cost_deg)
from _support.export_helpers import S_UT, rotation

# MAVLink MAV_SENSOR_ORIENTATION entries that are the same rotation under two names (mavlink/mavlink PR #1540)
KNOWN_DUPLICATES = {27: 10, 26: 14}


def test_table_is_the_shared_enum():
    values = [o.value for o in ORIENTATIONS]
    assert values == [v for v in range(41) if v != 38]  # 38 left out: ArduPilot's matrix is not orthonormal
    by_value = {o.value: o for o in ORIENTATIONS}
    assert by_value[2].name == "YAW_90" and by_value[8].name == "ROLL_180" and by_value[40].name == "ROLL_90_PITCH_315"
    for o in ORIENTATIONS:
        m = o.matrix
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(m) == pytest.approx(1.0)
        entry, resid = nearest_orientation(m)
        assert entry.value == KNOWN_DUPLICATES.get(o.value, o.value) and resid < 1e-6


def test_entries_match_the_firmware_switch():
    # a few entries of ArduPilot's Vector3::rotate / PX4's rotate_3f, written out as v' = M v
    np.testing.assert_allclose(orientation_matrix(0, 0, 90), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(orientation_matrix(90, 0, 0), [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)
    h = np.sqrt(0.5)  # PITCH_315: tmp = h (x - z); z = h (x + z); x = tmp
    np.testing.assert_allclose(orientation_matrix(0, 315, 0), [[h, 0, -h], [0, 1, 0], [h, 0, h]], atol=1e-12)
    # ROLL_90_YAW_45: roll first, then yaw (tmp = z; z = y; y = -tmp; then the YAW_45 step)
    v = np.array([0.3, -0.5, 0.8])
    r = np.array([v[0], -v[2], v[1]])
    np.testing.assert_allclose(orientation_matrix(90, 0, 45) @ v, [h * (r[0] - r[1]), h * (r[0] + r[1]), r[2]])


def test_classify_rotation_and_reflection():
    r = orientation_matrix(180, 0, 90) @ rotation([1, 2, 0.5], 3.0)
    info = classify_matrix(r @ S_UT)
    assert not info.reflection and info.nearest.value == 10
    assert info.residual_deg == pytest.approx(3.0, abs=1e-9) and info.angle_deg > 170
    assert "nearest autopilot orientation 10 ROTATION_ROLL_180_YAW_90 (3.00 deg from it)" in info.describe()
    mirrored = classify_matrix(np.diag([1.0, 1.0, -1.0]) @ orientation_matrix(0, 0, 90) @ S_UT)
    assert mirrored.reflection and "--axes" in mirrored.describe() and "mirror" in mirrored.describe()
    assert mirrored.residual_deg < 1e-6  # a flipped axis of an on-grid mounting: exactly one enum entry away


def test_heading_cost():
    assert rotation_heading_cost_deg(orientation_matrix(0, 0, 2.0), 60.0) == pytest.approx(2.0, abs=1e-9)
    # a roll error tilts the field's vertical part into the horizontal: about tan(dip) times the angle
    assert rotation_heading_cost_deg(orientation_matrix(1.0, 0, 0), 60.0) == pytest.approx(1.73, abs=0.01)
    assert rotation_heading_cost_deg(np.eye(3), 60.0) == 0.0


def test_summary_names_the_rotation_and_nearest_orientation():
    from compasscal.report.summary import format_calibration
    from _support.export_helpers import make_cal

    flipped = make_cal(matrix=orientation_matrix(181.0, 0, 90) @ S_UT, frame="accelerometer")
    text = format_calibration(flipped)
    assert "mounting rotation" in text and "nearest autopilot orientation 10 ROTATION_ROLL_180_YAW_90" in text
    assert "1.00 deg from it" in text
    assert "mounting rotation" not in format_calibration(make_cal())  # frame sensor: no rotation determined


def test_summary_names_an_axis_mapping():
    from compasscal.report.summary import format_calibration
    from _support.export_helpers import make_cal

    text = format_calibration(make_cal(metadata={"input_axes": {"mag": "flu", "accel": "flu"}}))
    assert "input axes" in text and "magnetometer flu, accelerometer flu (mapped to body FRD" in text
    assert "input axes" not in format_calibration(make_cal(metadata={"input_axes": {"mag": "frd", "accel": "frd"}}))
