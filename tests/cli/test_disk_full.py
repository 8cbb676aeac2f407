"""A disk that fills while an output is written: exit 2, one line naming the problem and the fix, the file that was
there before left as it was, no temporary left beside it (every output goes through compasscal.core.atomic)."""

import errno
import os

import pytest

import compasscal.core.atomic as atomic
from compasscal.cli.main import main


@pytest.fixture
def full_disk(monkeypatch):
    def no_space(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic.os, "fsync", no_space)


@pytest.fixture
def calibration(tmp_path):
    csv = tmp_path / "rec.csv"
    assert main(["simulate", "-n", "400", "-o", str(csv), "-q"]) == 0
    cal = tmp_path / "cal.json"
    assert main(["calibrate", str(csv), "-o", str(cal), "-q"]) == 0
    return csv, cal


@pytest.mark.parametrize("command", ["calibrate", "export"])
def test_disk_full_leaves_the_old_file_and_no_temporary(tmp_path, capsys, calibration, full_disk, command):
    csv, cal = calibration
    out = tmp_path / "out" / ("new.json" if command == "calibrate" else "new.m")
    out.parent.mkdir()
    out.write_text("the previous output\n")
    argv = (["calibrate", str(csv), "-o", str(out)] if command == "calibrate"
            else ["export", str(cal), "--format", "matlab", "-o", str(out)])
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "No space left on device; the disk is full: free space or write the output " \
                                   "elsewhere" in err
    assert out.read_text() == "the previous output\n"
    assert sorted(p.name for p in out.parent.iterdir()) == ["new.json" if command == "calibrate" else "new.m"]
