"""Reading a small input file: one message per way it fails, naming the file and what it should be."""

import pytest

from compasscal.core.errors import CalibrationFileError, InputError
from compasscal.core.small_file import read_small_file


def test_the_bytes_of_a_small_file(tmp_path):
    path = tmp_path / "plan.toml"
    path.write_bytes(b"method = 'paper'\n")
    assert read_small_file(path, 1024, "vehicle plan", InputError) == b"method = 'paper'\n"


def test_each_failure_names_the_file_and_what_it_should_be(tmp_path):
    with pytest.raises(CalibrationFileError, match=r"cal\.json: no such calibration file"):
        read_small_file(tmp_path / "cal.json", 1024, "calibration file", CalibrationFileError)
    with pytest.raises(InputError, match="is a directory, not a vehicle plan"):
        read_small_file(tmp_path, 1024, "vehicle plan", InputError)
    big = tmp_path / "big.json"
    big.write_bytes(b"x" * 2049)
    with pytest.raises(InputError, match="over 2 kB, not a vehicle plan"):
        read_small_file(big, 2048, "vehicle plan", InputError)
    with pytest.raises(CalibrationFileError, match="over 1 MB, not a calibration file"):
        huge = tmp_path / "huge.json"
        huge.write_bytes(b"x" * ((1 << 20) + 1))
        read_small_file(huge, 1 << 20, "calibration file", CalibrationFileError)
    # exactly the limit is accepted
    assert len(read_small_file(big, 2049, "vehicle plan", InputError)) == 2049
