"""``-`` reads a CSV recording from standard input (calibrate, apply, heading), and ``flight --json`` prints exactly
one JSON document on standard output with every message on standard error. Run as real processes with pipes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.cli.main import main

COMPASSCAL = [sys.executable, "-m", "compasscal.cli.main"]


def _run(args, *, stdin: bytes | None = None, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(COMPASSCAL + args, input=stdin if stdin is not None else b"", cwd=cwd,
                          capture_output=True, timeout=300, env={**os.environ, "PYTHONWARNINGS": "ignore"})


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    d = tmp_path_factory.mktemp("stdin")
    assert main(["simulate", "--motion", "sphere", "-n", "1200", "--seed", "4", "-o", str(d / "sim.csv"), "-q"]) == 0
    return d, d / "sim.csv"


def test_calibrate_from_standard_input_equals_the_file(sim):
    d, csv = sim
    assert main(["calibrate", str(csv), "-o", str(d / "from_file.json")]) == 0
    res = _run(["calibrate", "-", "--json"], stdin=csv.read_bytes(), cwd=d)
    assert res.returncode == 0, res.stderr.decode()
    doc = json.loads(res.stdout)                       # exactly one JSON document on stdout
    from_file = Calibration.load(d / "from_file.json")
    assert doc["offset"] == from_file.offset.tolist() and doc["matrix"] == from_file.matrix.tolist()
    assert doc["source"] == "<standard input>" and doc["provenance"]["source_format"] == "csv"
    assert b"samples read" in res.stderr


def test_apply_and_heading_from_standard_input(sim):
    d, csv = sim
    cal = d / "cal.json"
    assert main(["calibrate", str(csv), "-o", str(cal)]) == 0
    res = _run(["apply", str(cal), "-", "-o", "applied.csv"], stdin=csv.read_bytes(), cwd=d)
    assert res.returncode == 0, res.stderr.decode()
    assert main(["apply", str(cal), str(csv), "-o", str(d / "applied_file.csv")]) == 0
    assert (d / "applied.csv").read_text() == (d / "applied_file.csv").read_text()
    res = _run(["heading", "-", "--cal", str(cal), "--json"], stdin=csv.read_bytes(), cwd=d)
    assert res.returncode == 0, res.stderr.decode()
    assert json.loads(res.stdout)["samples"] == 1200


def test_empty_standard_input_is_bad_input(sim):
    d, _ = sim
    res = _run(["calibrate", "-", "-o", "x.json"], stdin=b"", cwd=d)
    assert res.returncode == 2
    err = res.stderr.decode().strip().splitlines()
    assert len(err) == 1 and "standard input is empty" in err[0]
    assert not (d / "x.json").exists()


def test_flight_json_is_the_one_document_on_stdout(tmp_path):
    assert main(["simulate", "--scenario", "flight", "-o", str(tmp_path / "f.csv"), "--seed", "1", "-q"]) == 0
    res = _run(["flight", "f.csv", "--date", "2026-06-01", "-o", "cal.json", "--json"], cwd=tmp_path)
    assert res.returncode == 0, res.stderr.decode()
    doc = json.loads(res.stdout)
    saved = json.loads((tmp_path / "cal.json").read_text())
    assert doc == saved and doc["format"] == "compasscal/1"
    # the summary went to standard error
    assert b"held-back residual" in res.stderr and b"calibration -> cal.json" in res.stderr
    assert np.isfinite(doc["offset"]).all()
