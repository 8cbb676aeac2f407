"""Format detection from content, and clear errors for empty / wrong-type files."""

from __future__ import annotations

import shutil
import warnings

import pytest

from compasscal.core.errors import InputError, LogFormatError
from compasscal.io import detect_format, read_recording
from _support.shared_data import shared_data


def test_content_not_extension(tmp_path):
    ulog = tmp_path / "flight.dat"
    shutil.copy(shared_data("logs/px4_sample.ulg"), ulog)
    df = tmp_path / "flight.csv"  # a DataFlash log with a misleading extension
    shutil.copy(shared_data("logs/ardupilot_plane_test.BIN"), df)
    assert detect_format(ulog) == "ulog"
    assert detect_format(df) == "dataflash"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert read_recording(df).units == "mgauss"
    bag1 = tmp_path / "old.bag"
    bag1.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 64)
    assert detect_format(bag1) == "rosbag1"
    csv = tmp_path / "table.txt"
    csv.write_text("t,mx,my,mz\n0,1,2,3\n")
    assert detect_format(csv) == "csv"
    assert len(read_recording(csv, units="uT")) == 1


@pytest.mark.parametrize("name", ["empty.ulg", "empty.bin", "empty.bag", "empty.mcap"])
def test_empty_log(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(b"")
    with pytest.raises(LogFormatError, match=f"{name}: the file is empty"):
        read_recording(path)


@pytest.mark.parametrize("name,expect", [("text.ulg", "not a PX4 ULog"), ("text.bin", "not an ArduPilot DataFlash"),
                                         ("text.bag", "not a ROS 1 bag"), ("png.db3", "not a ROS 2 bag")])
def test_wrong_type_with_log_extension(tmp_path, name, expect):
    path = tmp_path / name
    path.write_bytes(b"\x89PNG\r\n\x1a\n" if name.startswith("png") else b"t,mx,my,mz\n0,1,2,3\n")
    with pytest.raises(LogFormatError, match=f"{name}: {expect}"):
        read_recording(path)


def test_missing_file_and_plain_directory(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_recording(tmp_path / "nothere.ulg")
    with pytest.raises(LogFormatError, match="not a ROS 2 bag"):
        read_recording(tmp_path)


def test_corrupt_ros1_bag(tmp_path):
    path = tmp_path / "bad.bag"
    path.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 4)
    with pytest.raises(LogFormatError, match="bad.bag"):
        read_recording(path)


def test_negative_instance(tmp_path):
    with pytest.raises(InputError, match="--instance"):
        read_recording(shared_data("logs/ardupilot_plane_test.BIN"), instance=-1)
