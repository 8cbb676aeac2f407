"""Bad input, round two (issue 22): output names, ignored options, usage errors; one line, exit 2, nothing written."""

from __future__ import annotations

import subprocess
import sys

import pytest

from compasscal.cli.main import main
from compasscal.simulation.flight import write_flight_csv
from _support.cli_errors import one_line
from _support.pipeline_helpers import simulated_calibration


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return simulated_calibration(tmp_path_factory.mktemp("round2"), seed=4)


@pytest.mark.parametrize("output,words", [("", ["output name is empty"]), (".", ["is a directory"]),
                                          ("/", ["is a directory"])])
def test_simulate_output_that_is_no_file(output, words, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "-n", "20", "-o", output]) == 2
    one_line(capsys, *words)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["heading", "calibrate", "apply", "export", "extract", "flight", "vehicle"])
def test_empty_output_name_for_every_command(command, files, capsys, tmp_path):
    rec, cal = files
    argv = {"heading": ["heading", str(rec), "--cal", str(cal)], "calibrate": ["calibrate", str(rec)],
            "apply": ["apply", str(cal), str(rec)], "export": ["export", str(cal), "--format", "json"],
            "extract": ["extract", str(rec)], "flight": ["flight", str(rec)],
            "vehicle": ["vehicle", "--turn", str(rec)]}[command]
    capsys.readouterr()
    assert main(argv + ["-o", ""]) == 2
    one_line(capsys, "output name is empty")


def test_fleet_empty_out(capsys, files):
    assert main(["fleet", str(files[0]), "--out", ""]) == 2
    one_line(capsys, "--out", "empty")


@pytest.mark.parametrize("extra,named", [(["--scenario", "flight", "--motion", "turn"], "--motion"),
                                         (["--scenario", "paper", "--dip", "70"], "--dip"),
                                         (["--vehicle-tilt", "5"], "--vehicle-tilt"),
                                         (["--scenario", "vehicle", "--misalignment", "3"], "--misalignment")])
def test_simulate_refuses_options_its_scenario_ignores(extra, named, capsys, tmp_path):
    out = tmp_path / "s.csv"
    assert main(["simulate", "-n", "300", "-o", str(out)] + extra) == 2
    one_line(capsys, named, "would be ignored")
    assert not out.exists()


def test_simulate_shaping_defaults_unchanged(tmp_path, capsys):
    out = tmp_path / "s.csv"
    assert main(["simulate", "-n", "50", "--motion", "tilt", "--max-tilt", "10", "-o", str(out)]) == 0
    assert "50 samples (tilt" in capsys.readouterr().out


def test_instance_on_a_csv_is_refused(files, capsys):
    assert main(["calibrate", str(files[0]), "--instance", "7"]) == 2
    one_line(capsys, "--instance 7", "CSV")


def test_flight_all_refuses_a_file_name(tmp_path, capsys):
    log = tmp_path / "f.csv"
    write_flight_csv(log, seed=1, duration_s=60.0)
    assert main(["flight", str(log), "--instance", "all", "-o", str(tmp_path / "f.json")]) == 2
    one_line(capsys, "give a folder")
    assert not (tmp_path / "f.json").exists()
    assert main(["flight", str(log), "-o", str(tmp_path / "missing" / "c.json")]) == 2
    one_line(capsys, "does not exist")


@pytest.mark.parametrize("argv", [["calibrate", "--model", "nope", "x.csv"], ["simulate", "-q", "-o", "x", "-n", "y"],
                                  ["live", "-q"], ["nosuch"], ["export", "-q", "c.json"]])
def test_usage_error_is_one_line_with_the_help_hint(argv):
    proc = subprocess.run([sys.executable, "-m", "compasscal.cli.main"] + argv, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and "--help'" in lines[0], proc.stderr
    assert "usage:" not in proc.stderr
