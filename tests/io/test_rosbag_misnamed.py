"""A bag file whose content is of one kind and whose name the bag library opens as another: one line naming the
format and the rename, never the library's own confusion (a ROS 2 .db3 named .bag was "UnicodeDecodeError: 'utf-8'
codec can't decode byte", a ROS 1 bag named .db3 "file is not a database"). The library (rosbags' AnyReader) takes
a .bag as ROS 1 and any other name as ROS 2, whose storage it picks by .db3 / .mcap, compared as written."""

from __future__ import annotations

import shutil
import warnings

import numpy as np
import pytest
from _support.log_writers import write_ros2_bag

from compasscal.cli.main import main
from compasscal.core.errors import LogFormatError
from compasscal.io import read_recording

ROS1_HEAD = b"#ROSBAG V2.0\n" + bytes(range(256)) * 4
MCAP_HEAD = b"\x89MCAP0\r\n" + b"\x00" * 200


@pytest.fixture(scope="module")
def db3(tmp_path_factory):
    """A real ROS 2 bag's SQLite storage file, alone (25 magnetometer messages)."""
    k = np.arange(25)
    field_t = np.column_stack([20e-6 + 1e-8 * k, np.full(25, -5e-6), np.full(25, -42e-6)])
    bag = write_ros2_bag(tmp_path_factory.mktemp("bag") / "bag", field_t)
    return next(bag.glob("*.db3"))


@pytest.mark.parametrize("name,content,kind,rename", [
    ("ros2.bag", "db3", "a ROS 2 bag's SQLite storage", "ros2.db3"),
    ("ros2.mcap", "db3", "a ROS 2 bag's SQLite storage", "ros2.db3"),
    ("ROS2.DB3", "db3", "a ROS 2 bag's SQLite storage", "ROS2.db3"),
    ("ros1.db3", ROS1_HEAD, "a ROS 1 bag", "ros1.bag"),
    ("ros1", ROS1_HEAD, "a ROS 1 bag", "ros1.bag"),
    ("mcap.bag", MCAP_HEAD, "a ROS 2 bag's MCAP storage", "mcap.mcap"),
    ("mcap.db3", MCAP_HEAD, "a ROS 2 bag's MCAP storage", "mcap.mcap"),
])
def test_a_bag_of_another_kind_than_its_name_is_named_with_the_rename(db3, tmp_path, capsys, name, content, kind,
                                                                     rename):
    path = tmp_path / name
    if content == "db3":
        shutil.copy(db3, path)
    else:
        path.write_bytes(content)
    with pytest.raises(LogFormatError) as err:
        read_recording(path)
    message = str(err.value)
    assert message.startswith(f"{name}: {kind} by its content") and message.endswith(f"rename it {rename}")
    assert "\n" not in message
    # the command line: exit 2, that one line, no traceback
    assert main(["extract", str(path), "-o", str(tmp_path / "t.csv")]) == 2
    err_text = capsys.readouterr().err
    assert f"error: {message}" in err_text and "Traceback" not in err_text
    assert not (tmp_path / "t.csv").exists()


def test_renamed_as_the_message_says_the_bag_reads(db3, tmp_path):
    wrong = tmp_path / "flight.bag"
    shutil.copy(db3, wrong)
    with pytest.raises(LogFormatError, match="rename it flight.db3"):
        read_recording(wrong)
    right = wrong.rename(tmp_path / "flight.db3")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # the FLU-axes note
        rec = read_recording(right)
    assert len(rec) == 25 and rec.units == "uT"
    np.testing.assert_allclose(rec.mag[0], [20.0, -5.0, -42.0], rtol=1e-12)
