"""``calibrate -q``: the calibration file is all there is (no summary is computed or printed); the summary shows
only figures from the fit already made, and the report's ellipse fits are left to the report (issue 23)."""

import json

import pytest

from compasscal.data.calibration import Calibration
from compasscal.cli.main import main
from compasscal.report import metrics


@pytest.fixture
def sim_csv(tmp_path):
    path = tmp_path / "sim.csv"
    assert main(["simulate", "--motion", "sphere", "-n", "1500", "--seed", "4", "-o", str(path)]) == 0
    return path


def test_quiet_with_a_file_prints_nothing_and_fits_no_ellipse(sim_csv, tmp_path, capsys, monkeypatch):
    def no_fit(*args, **kwargs):
        raise AssertionError("the summary asked for an ellipse fit")

    monkeypatch.setattr(metrics, "fit_ellipse", no_fit)
    capsys.readouterr()
    quiet, loud = tmp_path / "quiet.json", tmp_path / "loud.json"
    assert main(["calibrate", str(sim_csv), "-o", str(quiet), "-q"]) == 0
    assert capsys.readouterr() == ("", "")
    assert main(["calibrate", str(sim_csv), "-o", str(loud)]) == 0
    out = capsys.readouterr().out
    assert "predicted heading error" in out
    line = next(x for x in out.splitlines() if x.startswith("horizontal ellipse (data)"))
    assert line.endswith(metrics.NOT_FITTED)
    assert f"calibration written to {loud}" in out
    # the same calibration either way: -q changes what is printed, not what is fitted
    assert json.loads(quiet.read_text())["offset"] == json.loads(loud.read_text())["offset"]
    assert Calibration.load(quiet).model == Calibration.load(loud).model


def test_quiet_without_an_output_still_prints_the_summary(sim_csv, capsys):
    capsys.readouterr()
    assert main(["calibrate", str(sim_csv), "-q"]) == 0
    captured = capsys.readouterr()
    assert "predicted heading error" in captured.out and captured.err == ""


def test_report_still_fits_the_data_ellipse(sim_csv, tmp_path):
    assert main(["calibrate", str(sim_csv), "-o", str(tmp_path / "c.json"), "--report", str(tmp_path / "r"), "-q"]) == 0
    horizontal = json.loads((tmp_path / "r" / "report_metrics.json").read_text())["horizontal"]
    assert horizontal["before"]["flattening"] > horizontal["after"]["flattening"] >= 0.0
