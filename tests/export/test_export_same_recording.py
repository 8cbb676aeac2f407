"""One parameter file is one recording's (badinput3): the recording is told by the fingerprint of its bytes that the
calibration file records, not by its path: the same log copied to two paths is one recording, two vehicles' logs
written one after the other to one path are two."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys

from compasscal.cli.main import main
from compasscal.data.calibration import Calibration
from compasscal.data.provenance import provenance_from_metadata, recording_fingerprint
from _support.export_helpers import make_cal


def _cal_of(log, instance: int, path):
    """A calibration of compass ``instance`` fitted to the file ``log`` as it is now (its provenance made as
    calibrate and flight make it), saved to ``path``."""
    meta = {"format": "dataflash", "instance": instance, "onboard_calibration": {"autopilot": "ardupilot"}}
    cal = make_cal(offset=(instance, 2.0, 3.0),
                   metadata={"flight": {"format": "dataflash", "instance": instance, "source": str(log)},
                             "provenance": provenance_from_metadata(meta, str(log))})
    cal.save(path)
    return path


def _export(tmp_path, cals):
    target = tmp_path / "out.param"
    rc = main(["export", *map(str, cals), "--format", "ardupilot", "--instance", "all", "-o", str(target)])
    return rc, target


def test_the_same_log_copied_to_two_paths_is_one_recording(tmp_path, capsys):
    log = tmp_path / "a" / "flight.bin"
    log.parent.mkdir()
    log.write_bytes(b"\xa3\x95" + bytes(range(256)) * 5000)
    copy = tmp_path / "b" / "flight_copy.bin"
    copy.parent.mkdir()
    shutil.copy(log, copy)   # a plain copy: a new mtime, the same bytes
    rc, target = _export(tmp_path, [_cal_of(log, 0, tmp_path / "c0.json"), _cal_of(copy, 1, tmp_path / "c1.json")])
    assert rc == 0, capsys.readouterr().err
    assert "COMPASS_OFS2_X" in target.read_text()


def test_two_logs_written_to_one_path_are_two_recordings(tmp_path, capsys):
    log = tmp_path / "flight.bin"
    log.write_bytes(b"\xa3\x95" + b"vehicle A" * 1000)
    first = _cal_of(log, 0, tmp_path / "c0.json")
    log.write_bytes(b"\xa3\x95" + b"vehicle B" * 1000)   # the next vehicle's log, downloaded to the same name
    second = _cal_of(log, 1, tmp_path / "c1.json")
    rc, target = _export(tmp_path, [first, second])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "different recordings" in err[0] and "two recordings at one path" in err[0], err
    assert not target.exists()


def test_calibrate_records_the_fingerprint_of_the_file_and_of_standard_input(tmp_path):
    rec = tmp_path / "rec.csv"
    assert main(["simulate", "-n", "600", "--seed", "5", "-o", str(rec), "-q"]) == 0
    expected = {"size_bytes": rec.stat().st_size, "sha256": hashlib.sha256(rec.read_bytes()).hexdigest()}
    assert recording_fingerprint(rec) == expected
    assert main(["calibrate", str(rec), "-o", str(tmp_path / "file.json"), "-q"]) == 0
    assert Calibration.load(tmp_path / "file.json").metadata["provenance"]["fingerprint"] == expected
    with open(rec, "rb") as stdin:
        done = subprocess.run([sys.executable, "-m", "compasscal.cli.main", "calibrate", "-", "-o",
                               str(tmp_path / "stdin.json"), "-q"], stdin=stdin, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    prov = Calibration.load(tmp_path / "stdin.json").metadata["provenance"]
    assert prov["fingerprint"] == expected


def test_a_pipe_is_never_opened_to_be_fingerprinted(tmp_path):
    import os

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    assert recording_fingerprint(fifo) is None and recording_fingerprint(tmp_path / "missing") is None


def test_a_large_file_is_told_by_its_sampled_blocks(tmp_path):
    """Over SAMPLED_BLOCKS MiB the fingerprint reads that many blocks: a copy agrees, another recording of the very
    same size does not."""
    import numpy as np

    from compasscal.data.provenance import SAMPLED_BLOCKS

    size = (SAMPLED_BLOCKS + 1) << 20
    a, b, c = tmp_path / "a.bin", tmp_path / "b.bin", tmp_path / "c.bin"
    a.write_bytes(np.random.default_rng(1).bytes(size))
    b.write_bytes(np.random.default_rng(2).bytes(size))
    shutil.copy(a, c)
    fa = recording_fingerprint(a)
    assert fa == recording_fingerprint(c) and fa["size_bytes"] == size
    assert recording_fingerprint(b) != fa


def test_a_malformed_fingerprint_is_a_file_error():
    import pytest

    from compasscal.core.errors import CalibrationFileError
    from compasscal.data.provenance import read_provenance

    good = {"source_format": "csv", "fingerprint": {"size_bytes": 3, "sha256": "ab"}}
    assert read_provenance({"provenance": good}) == good
    for bad in ("ab", {"sha256": "ab"}, {"size_bytes": True, "sha256": "ab"}):
        with pytest.raises(CalibrationFileError, match="fingerprint"):
            read_provenance({"provenance": {"source_format": "csv", "fingerprint": bad}})


def test_a_table_extracted_from_a_log_is_that_logs_recording(tmp_path):
    """A calibration of an extracted table carries the log's fingerprint, as a flight calibration of the log does."""
    from compasscal.data.provenance import provenance_from_recording
    from compasscal.io import read_recording
    from _support.shared_data import shared_data

    log = shared_data("logs/ardupilot_plane_test.BIN")   # a tuning log
    table = tmp_path / "table.csv"
    assert main(["extract", str(log), "-o", str(table), "-q"]) == 0
    prov = provenance_from_recording(read_recording(table, units="mgauss"))
    assert prov["fingerprint"] == recording_fingerprint(log) != recording_fingerprint(table)
