"""A user error found right after the CSV is read exits 2 with its one line, every run: it used to abort with exit
134 in about 1 run in 5 under CPU load ("terminate called without an active exception"). The cause, from a core
dump: pyarrow's reader held the text as a Python buffer, released last on an Arrow worker thread after read_csv had
returned; that release takes the GIL, and once the interpreter is finalising the thread is ended inside a C++
destructor, which aborts (compasscal.io.arrow_input). The readers now hand pyarrow memory it owns."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
pacsv = pytest.importorskip("pyarrow.csv")

from compasscal.io import read_recording  # noqa: E402
from compasscal.io.csv_stream import read_csv_streamed  # noqa: E402


def _huge_readings_csv(path, rows: int) -> None:
    rng = np.random.default_rng(0)
    table = np.column_stack([np.arange(rows) * 0.01, rng.normal(size=(rows, 3)) * 1e301])
    with open(path, "w") as handle:
        handle.write("t,mx,my,mz\n")
        np.savetxt(handle, table, delimiter=",", fmt="%.6g")


@pytest.fixture
def python_buffers_given_to_pyarrow(monkeypatch):
    """Every pyarrow.csv.read_csv call whose input is a buffer made by pa.py_buffer (a Python object's memory)."""
    made: list = []
    given: list = []
    py_buffer, read_csv = pa.py_buffer, pacsv.read_csv

    def recording_py_buffer(obj):
        buf = py_buffer(obj)
        made.append(buf)
        return buf

    def checking_read_csv(source, *args, **kwargs):
        given.append(any(source is b for b in made))
        return read_csv(source, *args, **kwargs)

    monkeypatch.setattr(pa, "py_buffer", recording_py_buffer)
    monkeypatch.setattr(pacsv, "read_csv", checking_read_csv)
    return given


def test_the_readers_hand_pyarrow_memory_it_owns(tmp_path, python_buffers_given_to_pyarrow):
    csv = tmp_path / "r.csv"
    _huge_readings_csv(csv, 3000)
    whole = read_recording(str(csv), units="uT")                    # the whole-file reader (io/csv.py)
    streamed = read_csv_streamed(csv, units="uT", block_bytes=1 << 15)  # the block reader (io/csv_stream.py)
    assert streamed is not None
    np.testing.assert_array_equal(whole.mag, streamed.mag)   # the same values, read through the copy
    given = python_buffers_given_to_pyarrow
    assert len(given) >= 2 and not any(given)


def test_twenty_runs_of_a_user_error_after_the_read_all_exit_2(tmp_path):
    csv = tmp_path / "huge.csv"
    _huge_readings_csv(csv, 3000)
    codes, errors = [], set()
    for _ in range(20):
        run = subprocess.run([sys.executable, "-m", "compasscal.cli.main", "calibrate", str(csv), "-o",
                              str(tmp_path / "c.json")], capture_output=True, text=True, timeout=120)
        codes.append(run.returncode)
        errors.add(run.stderr)
    assert codes == [2] * 20
    (err,) = errors   # the same single line every run: nothing after it (no "terminate called", no "Aborted")
    assert err.count("\n") == 1 and "median magnitude" in err and "unit or scaling problem" in err
    assert not (tmp_path / "c.json").exists()


def test_a_bad_axis_spec_is_refused_before_the_recording_is_read(tmp_path, monkeypatch, capsys):
    import compasscal.io as io_module
    from compasscal.cli.main import main

    def no_read(*args, **kwargs):
        raise AssertionError("the recording was read before the options were checked")

    monkeypatch.setattr(io_module, "read_recording", no_read)
    csv = tmp_path / "r.csv"
    csv.write_text("t,mx,my,mz\n0,1,2,3\n")
    for option in ("--axes", "--accel-axes"):
        assert main(["calibrate", str(csv), option, "x,y", "-o", str(tmp_path / "c.json")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "axis spec 'x,y'" in err


def test_a_folder_the_system_refuses_names_the_fix(tmp_path, monkeypatch, capsys):
    # `--report /sys/rep` (root may "write" /sys by its permissions, mkdir there gives EPERM) printed only
    # "Operation not permitted"
    import errno
    import os

    from compasscal.cli.main import main

    csv = tmp_path / "r.csv"
    assert main(["simulate", "-n", "300", "-o", str(csv), "-q"]) == 0
    real_mkdir = os.mkdir

    def refusing_mkdir(path, *args, **kwargs):
        if "rep" in os.fspath(path):
            raise PermissionError(errno.EPERM, os.strerror(errno.EPERM), os.fspath(path))
        return real_mkdir(path, *args, **kwargs)

    monkeypatch.setattr(os, "mkdir", refusing_mkdir)
    capsys.readouterr()
    assert main(["calibrate", str(csv), "-o", str(tmp_path / "c.json"), "--report", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Operation not permitted; " in err and "give a path in a folder of your own" in err
