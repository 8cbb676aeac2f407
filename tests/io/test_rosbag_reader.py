"""ROS 2 bag reader, on bags written here with rosbags' writer."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from compasscal.core.errors import LogFormatError
from compasscal.io import detect_format, read_recording
from _support.log_writers import write_ros2_bag


def field(n):
    k = np.arange(n)
    return np.column_stack([20e-6 + 1e-8 * k, np.full(n, -5e-6), np.full(n, -42e-6)])  # tesla


def test_bag_directory_and_db3_file(tmp_path):
    path = write_ros2_bag(tmp_path / "bag", field(25))
    assert detect_format(path) == "rosbag2"
    with pytest.warns(UserWarning, match="FLU body axes"):
        rec = read_recording(path)
    assert rec.units == "uT" and len(rec) == 25
    np.testing.assert_allclose(rec.mag, field(25) * 1e6, rtol=1e-12)  # tesla -> uT
    np.testing.assert_allclose(rec.t_s, np.arange(25) * 0.01, atol=1e-6)
    np.testing.assert_allclose(rec.accel_mps2[:, 0], 0.1 * np.arange(25), atol=1e-9)  # specific force, m/s^2
    np.testing.assert_allclose(rec.accel_mps2[:, 2], 9.81)
    np.testing.assert_allclose(rec.gyro_rad_s[:, 2], 0.5)
    assert rec.metadata["axes"] == "flu" and rec.metadata["topic"] == "/imu/mag"
    db3 = next(path.glob("*.db3"))
    assert detect_format(db3) == "rosbag2"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert len(read_recording(db3)) == 25


def test_instance_selects_topic(tmp_path):
    path = write_ros2_bag(tmp_path / "bag2", field(5), extra_mag_topics=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = read_recording(path, instance=1)
        assert rec.metadata["topic"] == "/mag2/field"
        np.testing.assert_allclose(rec.mag[:, 0], 2 * field(5)[:, 0] * 1e6)
        with pytest.raises(LogFormatError, match="no magnetometer instance 2"):
            read_recording(path, instance=2)


def test_bag_without_magnetometer(tmp_path):
    path = write_ros2_bag(tmp_path / "nomag", field(3), with_mag=False)
    with pytest.raises(LogFormatError, match=r"nomag: bag has no sensor_msgs/msg/MagneticField topic \(found: "
                                             r"/imu/data \(sensor_msgs/msg/Imu\), /status"):
        read_recording(path)


def test_broken_bag_directory(tmp_path):
    path = write_ros2_bag(tmp_path / "broken", field(3))
    (path / "metadata.yaml").write_text("this: [is not: a rosbag2 metadata")
    with pytest.raises(LogFormatError, match="broken"):
        read_recording(path)


def test_fake_db3(tmp_path):
    path = tmp_path / "fake.db3"
    path.write_bytes(b"SQLite format 3\x00" + b"\x00" * 200)
    with pytest.raises(LogFormatError, match="fake.db3"):
        read_recording(path)


def test_ros1_bag(tmp_path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    MF, Header = ts.types["sensor_msgs/msg/MagneticField"], ts.types["std_msgs/msg/Header"]
    Time, V3 = ts.types["builtin_interfaces/msg/Time"], ts.types["geometry_msgs/msg/Vector3"]
    path = tmp_path / "old.bag"
    with Writer(path) as w:
        conn = w.add_connection("/mag", MF.__msgtype__, typestore=ts)
        for k in range(5):
            msg = MF(header=Header(seq=k, stamp=Time(sec=100 + k, nanosec=0), frame_id="m"),
                     magnetic_field=V3(x=1e-5, y=2e-5, z=3e-5), magnetic_field_covariance=np.zeros(9))
            w.write(conn, (100 + k) * 10**9, ts.serialize_ros1(msg, MF.__msgtype__))
    assert detect_format(path) == "rosbag1"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = read_recording(path)
    np.testing.assert_allclose(rec.mag, np.tile([10.0, 20.0, 30.0], (5, 1)))
    np.testing.assert_allclose(rec.t_s, np.arange(5.0))
    assert rec.accel_mps2 is None
