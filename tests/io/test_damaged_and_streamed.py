"""Damaged logs end in one line (never a hang, never pyulog's prints on stdout); pipes and devices are read once."""

import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from _support.shared_data import shared_data
from compasscal.cli.main import main
from compasscal.core.errors import LogFormatError
from compasscal.io import read_recording
from compasscal.io.ulog import _text, check_definitions

def real_log(name: str) -> Path:
    """Path of a real log in ../shared/data/logs (``shared_data``: skipped when absent, a failure under CI)."""
    return shared_data(f"logs/{name}")


def definitions_end(data: bytes) -> int:
    pos = 16
    while data[pos + 2] not in b"ALC":
        pos += 3 + (data[pos] | data[pos + 1] << 8)
    return pos


@pytest.mark.parametrize("cut", ["header", "definitions"])
@pytest.mark.parametrize("fill", [b"\xff", b"\x00"])
def test_erased_flash_after_the_header_is_refused_at_once(tmp_path, cut, fill):
    data = real_log("px4_sample.ulg").read_bytes()
    keep = 16 if cut == "header" else definitions_end(data) // 2
    bad = tmp_path / "erased.ulg"
    bad.write_bytes(data[:keep] + fill * 5000)
    start = time.monotonic()
    if fill == b"\xff":
        with pytest.raises(LogFormatError, match=r"corrupt ULog at byte \d+"):
            read_recording(bad)
    else:  # NUL headers advance one byte at a time and end: pyulog finishes, finds nothing usable
        with pytest.raises(LogFormatError):
            read_recording(bad)
    assert time.monotonic() - start < 10


def test_a_damaged_header_joined_to_the_tail_by_a_cut_zero_run_is_refused_at_once(tmp_path):
    # found by the long fuzz run: a header (size 102, type 0) inside the definitions, then zeroed bytes, then the
    # end. The original file reads; with the zero run cut out the header's message runs past the end, where pyulog
    # seeks backwards forever. What pyulog reads is checked too.
    data = real_log("px4_sample.ulg").read_bytes()
    pos = 16  # the seventh definitions message (a 102-byte format): keep its size bytes, zero the rest
    for _ in range(6):
        pos += 3 + (data[pos] | data[pos + 1] << 8)
    assert data[pos + 1] == 0 and data[pos] > 16
    bad = tmp_path / "cut.ulg"
    bad.write_bytes(data[:pos + 2] + b"\x00" * 562)
    start = time.monotonic()
    with pytest.raises(LogFormatError, match=r"corrupt ULog at byte \d+ \(counted without the \d+ erased"):
        read_recording(bad)
    assert time.monotonic() - start < 10


def test_definitions_walk_accepts_every_real_ulog():
    for name in ("px4_sample.ulg", "px4_esc_status_log.ulg", "px4_sitl_tagged_params.ulg"):
        check_definitions(real_log(name).read_bytes(), name)


def test_info_values_that_are_not_text_become_text():
    assert _text(b"v1.\xff") == "v1.\ufffd" and _text(12) == "12" and _text(None) is None and _text("x") == "x"


def test_pyulog_prints_stay_off_stdout(tmp_path, capsys):
    data = bytearray(real_log("px4_sample.ulg").read_bytes())
    start = definitions_end(bytes(data))
    data[start + 5000:start + 5400] = b"\xfe" * 400  # damaged data section: pyulog prints and recovers
    bad = tmp_path / "damaged.ulg"
    bad.write_bytes(bytes(data))
    out = tmp_path / "table.csv"
    with pytest.warns(UserWarning, match="corrupt"):
        assert main(["extract", str(bad), "-o", str(out)]) == 0
    assert capsys.readouterr().out == ""


def test_sensor_combined_repeats_by_time_stamp_not_value():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = read_recording(real_log("px4_sample.ulg"))
    assert len(rec) == 6759  # distinct timestamp + magnetometer_timestamp_relative
    assert np.sum(np.all(np.diff(rec.mag, axis=0) == 0, axis=1)) > 700  # unchanged readings, kept


def test_pipe_into_dev_stdin(tmp_path):
    rec = tmp_path / "rec.csv"
    assert main(["simulate", "-n", "500", "--seed", "3", "-o", str(rec)]) == 0
    cal = tmp_path / "cal.json"
    done = subprocess.run([sys.executable, "-m", "compasscal.cli.main", "calibrate", "/dev/stdin", "-o", str(cal)],
                          input=rec.read_bytes(), capture_output=True)
    assert done.returncode == 0, done.stderr
    assert b"500 samples read" in done.stdout and cal.exists()


def test_ulog_through_a_pipe(tmp_path):
    log = real_log("px4_sample.ulg")
    out = tmp_path / "t.csv"
    done = subprocess.run([sys.executable, "-m", "compasscal.cli.main", "extract", "/dev/stdin", "-o", str(out)],
                          input=log.read_bytes(), capture_output=True)
    assert done.returncode == 0, done.stderr
    assert len(out.read_text().splitlines()) == 6760


def test_dev_zero_refused_at_once(tmp_path, capsys):
    start = time.monotonic()
    assert main(["calibrate", "/dev/zero", "-o", str(tmp_path / "c.json")]) == 2
    assert time.monotonic() - start < 5
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "/dev/zero" in err[0] and not (tmp_path / "c.json").exists()


@pytest.mark.parametrize("fill", [b"\x00", b"\xff"])
def test_megabytes_of_erased_bytes_in_the_data_are_skipped_at_once(tmp_path, fill):
    """pyulog steps through such a run byte by byte (minutes for a few MB); the run is cut out before it reads."""
    data = real_log("px4_sample.ulg").read_bytes()
    start = definitions_end(data)
    middle = start + (len(data) - start) // 2
    cases = {"most": data[:start + 100] + fill * (len(data) - start - 100),
             "middle": data[:middle] + fill * 1_500_000 + data[middle + 1_500_000:]}
    for label, damaged in cases.items():
        bad = tmp_path / f"{label}.ulg"
        bad.write_bytes(damaged)
        began = time.monotonic()
        if label == "most":  # nothing left to read
            with pytest.raises(LogFormatError, match="no magnetometer"):
                read_recording(bad)
        else:
            with pytest.warns(UserWarning, match="erased or zeroed"):
                rec = read_recording(bad)
            assert 2000 < len(rec) < 6759
        assert time.monotonic() - began < 10, label


def test_a_zeroed_dataflash_format_record_is_cut_off_instead_of_hanging(tmp_path):
    # found by the long fuzz run: zeroed flash right after an FMT record's head declares a message type of length
    # 0, past which pymavlink's reader never advances (it looped forever in init_clock)
    from compasscal.io.dataflash import first_bad_format

    data = real_log("ardupilot_plane_test.BIN").read_bytes()
    assert first_bad_format(data) is None  # the intact log: nothing cut
    fmt = [i for i in range(len(data) - 3) if data[i:i + 3] == b"\xa3\x95\x80"]
    at = fmt[40]  # the 41st format record; 11,640 zeroed bytes from its Type byte on, then the log goes on
    bad = tmp_path / "zeroed.BIN"
    bad.write_bytes(data[:at + 3] + b"\x00" * 11_640 + data[at + 3 + 11_640:])
    assert first_bad_format(bad.read_bytes()) == at
    start = time.monotonic()
    with pytest.raises(LogFormatError):  # what is left before the damage holds no magnetometer samples
        read_recording(bad)
    assert time.monotonic() - start < 10


def test_no_real_dataflash_log_has_a_damaged_format_record():
    from compasscal.io.dataflash import first_bad_format

    for name in ("ardupilot_plane_test.BIN", "arduplane_423_center_0003.bin", "dronekit_la_log171.bin"):
        assert first_bad_format(real_log(name).read_bytes()) is None, name
