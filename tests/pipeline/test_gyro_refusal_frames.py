"""calibrate's gyro-against-magnetometer check by frame (reviewer2): without an accelerometer (none recorded, or
--no-accel) a magnetometer mounted at a right angle to the IMU is legitimate, a warning naming the --axes that undo
it; where the heading takes the field in the IMU's axes a mirror is refused, offering the mirror reading only; a
long high-rate recording is judged on contiguous rows, not skipped."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from _support.gyro_sim import SWAP_XY, hand_held
from compasscal.core.errors import InputError
from compasscal.data.axes import parse_axes, remap
from compasscal.heading.conventions import check_conventions
from compasscal.pipeline import kinematic, run_calibration

#: right-angle mounts (rotations, det +1) as b_mag = Q b_imu: yaw 180, yaw 90, roll 180, AK8963 in an MPU-9250
#: (its x, y, z are the IMU's y, x, -z)
MOUNTS = {"yaw180": np.diag([-1.0, -1.0, 1.0]),
          "yaw90": np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
          "roll180": np.diag([1.0, -1.0, -1.0]),
          "ak8963": np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])}


def _mounted(Q: np.ndarray, n: int = 3000, **kw):
    """A simulated hand-held sphere whose magnetometer reads the true field b as Q b (before its distortion)."""
    sim, rec, b = hand_held(n, **kw)
    tr = sim.truth
    return sim, dataclasses.replace(rec, mag=(b @ Q.T) @ tr.distortion.T + tr.offset), b


def _turned(warning: str) -> np.ndarray:
    return parse_axes(re.search(r"pass --axes (\S+) \(its axes in the IMU's\)", warning).group(1))


@pytest.mark.parametrize("name", sorted(MOUNTS))
def test_right_angle_mount_in_the_sensor_frame_is_a_warning_naming_the_axes_that_undo_it(name):
    """The gyro cannot tell a mirror Q from the rotation -Q: without an accelerometer a mount is no refusal."""
    Q = MOUNTS[name]
    _, rec, b = _mounted(Q)
    warnings_ = check_conventions(rec, field_body=b @ Q.T, refuse_gyro=True, sensor_frame=True)
    assert len(warnings_) == 1 and "mounted turned" in warnings_[0]
    # the named reading undoes the mount (v_body = M v_sensor): known truth, not a pinned string
    assert np.allclose(_turned(warnings_[0]) @ Q, np.eye(3))
    with pytest.raises(InputError, match="mirrored against the gyro"):
        check_conventions(rec, field_body=b @ Q.T, refuse_gyro=True)


@pytest.mark.parametrize("name", ["yaw180", "yaw90", "roll180"])
def test_right_angle_mount_with_no_accel_calibrates_with_the_warning(name):
    """Was exit 2 (InputError) with --no-accel: run.py refused whatever the frame."""
    Q = MOUNTS[name]
    _, rec, _ = _mounted(Q)
    run = run_calibration(rec, use_accel=False)
    found = [n for n in run.notes if n.startswith("the gyro does not explain")]
    assert len(found) == 1 and np.allclose(_turned(found[0]) @ Q, np.eye(3))
    # followed as the warning says (--axes with --accel-axes frd: --axes alone would turn the gyro too), it is gone
    spec = re.search(r"pass --axes (\S+) ", found[0]).group(1)
    again = run_calibration(remap(rec, mag_axes=spec, accel_axes="frd"), use_accel=False)
    assert "--accel-axes" in found[0] and not [n for n in again.notes if n.startswith("the gyro does not explain")]


def test_mirror_refusal_offers_the_mirror_reading_only():
    """The refusal used to offer the negation as well, a rotation that a body-frame fit absorbs with the heading
    reversed (swap.csv: full-accel, 0.08 deg predicted, 180 deg wrong)."""
    _, rec, b = _mounted(np.eye(3))
    with pytest.raises(InputError) as err:
        check_conventions(rec, field_body=b @ SWAP_XY.T, refuse_gyro=True)
    text = str(err.value)
    assert "negated" not in text and "--columns" in text
    mirror = re.search(r"--axes (\S+)!", text).group(1)
    assert np.allclose(parse_axes(mirror + "!") @ SWAP_XY, np.eye(3))
    # the same without an accelerometer: a warning naming both readings, which differ by the field's sign
    warnings_ = check_conventions(rec, field_body=b @ SWAP_XY.T, refuse_gyro=True, sensor_frame=True)
    assert len(warnings_) == 1 and "reverses the heading" in warnings_[0]
    assert np.allclose(parse_axes(re.search(r"pass --axes (\S+) ", warnings_[0]).group(1)) @ SWAP_XY, -np.eye(3))


def test_wrong_gyro_units_are_refused_in_the_sensor_frame_too():
    """Not a mounting: no frame makes a deg/s gyro read as rad/s right."""
    _, rec, b = _mounted(np.eye(3))
    wrong = dataclasses.replace(rec, gyro_rad_s=np.radians(rec.gyro_rad_s))
    with pytest.raises(InputError, match="--gyro-units rad/s"):
        check_conventions(wrong, field_body=b, refuse_gyro=True, sensor_frame=True)


def test_long_500hz_recording_is_judged_on_contiguous_rows():
    """120000 rows at 500 Hz: the representative sample's 250-row blocks (0.5 s) held no 1-s pair, so the check
    returned nothing; contiguous AGREEMENT_BLOCK_S blocks find the mirror and the units."""
    sim, rec, b = _mounted(np.eye(3), n=120_000, duration_s=240.0)
    rows = kinematic.agreement_rows(rec)
    assert rows.sum() <= kinematic.AGREEMENT_MAX_ROWS
    edges = np.flatnonzero(np.diff(np.concatenate([[0], rows.astype(int), [0]])))
    dt = float(np.median(np.diff(rec.t_s)))
    assert np.all(np.diff(edges)[::2] * dt >= kinematic.AGREEMENT_BLOCK_S)
    figures = kinematic.gyro_agreement(rec, b @ SWAP_XY.T)
    assert figures is not None and figures["share"] > 1.0
    with pytest.raises(InputError, match="--columns"):
        check_conventions(rec, field_body=b @ SWAP_XY.T, refuse_gyro=True)
    wrong = dataclasses.replace(rec, gyro_rad_s=np.radians(rec.gyro_rad_s))
    with pytest.raises(InputError, match="--gyro-units rad/s"):
        run_calibration(wrong)
