"""``-o -`` is standard output for apply and heading, as for calibrate (a file literally named "-" was written);
with ``-`` as the input too (standard input) the "is also an input" refusal does not fire; the summary then goes to
standard error, and a refusal found after the last row leaves standard output empty. Run as real processes."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from compasscal.cli.main import main

COMPASSCAL = [sys.executable, "-m", "compasscal.cli.main"]


def _run(args, cwd, stdin: bytes = b"") -> subprocess.CompletedProcess:
    return subprocess.run(COMPASSCAL + args, input=stdin, cwd=cwd, capture_output=True, timeout=300,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    d = tmp_path_factory.mktemp("dash")
    assert main(["simulate", "-n", "400", "--seed", "3", "-o", str(d / "sim.csv"), "-q"]) == 0
    assert main(["calibrate", str(d / "sim.csv"), "-o", str(d / "cal.json"), "-q"]) == 0
    return d


@pytest.mark.parametrize("from_stdin", [False, True])
def test_apply_dash_writes_standard_output(sim, from_stdin):
    assert main(["apply", str(sim / "cal.json"), str(sim / "sim.csv"), "-o", str(sim / "file.csv"), "-q"]) == 0
    source = "-" if from_stdin else str(sim / "sim.csv")
    res = _run(["apply", "cal.json", source, "-o", "-"], sim, (sim / "sim.csv").read_bytes() if from_stdin else b"")
    assert res.returncode == 0, res.stderr
    assert res.stdout == (sim / "file.csv").read_bytes()
    assert b"-> standard output" in res.stderr
    assert not (sim / "-").exists()


@pytest.mark.parametrize("from_stdin", [False, True])
def test_heading_dash_writes_standard_output(sim, from_stdin):
    assert main(["heading", "--cal", str(sim / "cal.json"), str(sim / "sim.csv"), "-o", str(sim / "h.csv"),
                 "-q"]) == 0
    source = "-" if from_stdin else "sim.csv"
    res = _run(["heading", "--cal", "cal.json", source, "-o", "-"], sim,
               (sim / "sim.csv").read_bytes() if from_stdin else b"")
    assert res.returncode == 0, res.stderr
    assert res.stdout == (sim / "h.csv").read_bytes()
    assert b"wrote standard output" in res.stderr and b"samples:" in res.stderr
    assert not (sim / "-").exists()


def test_heading_dash_with_json_is_refused(sim):
    res = _run(["heading", "--cal", "cal.json", "sim.csv", "-o", "-", "--json"], sim)
    assert res.returncode == 2 and res.stdout == b""
    assert res.stderr.decode().strip().count("\n") == 0 and b"both write standard output" in res.stderr


def test_refusal_after_the_last_row_writes_nothing_to_standard_output(sim):
    # the readings read as nT against a uT calibration: refused by the magnitude check once every row is written
    res = _run(["apply", "cal.json", "sim.csv", "--units", "nT", "-o", "-"], sim)
    assert res.returncode == 2 and res.stdout == b"", res.stderr


@pytest.mark.parametrize("command", [
    ["extract", "{log}"],
    ["flight", "{log}"],
    ["simulate", "-n", "400"],
])
def test_commands_that_write_files_refuse_dash(command, sim, tmp_path, capsys):
    """Only calibrate, apply, heading and export put their result on standard output: the others print their
    summary there and write sidecars beside their files, so ``-o -`` is refused before anything is read or written
    (it made ``flight -o - > cal.json`` text plus JSON, and extract a stray ``./-.meta.json``)."""
    from _support.shared_data import shared_data
    log = str(shared_data("logs/ardupilot_plane_test.BIN"))
    args = [a.format(log=log) for a in command]   # vehicle and live go through the same check_outputs
    os.chdir(tmp_path)
    assert main(args + ["-o", "-"]) == 2
    err = capsys.readouterr().err
    assert "-o -: this command writes files, not standard output" in err and "Traceback" not in err
    assert os.listdir(tmp_path) == []
