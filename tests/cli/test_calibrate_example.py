"""``compasscal calibrate --example`` (README command 1): a simulated recording that says it is simulated."""

from __future__ import annotations

import numpy as np

from compasscal.data.calibration import Calibration
from compasscal.cli.main import main
from compasscal.simulation import PAPER_OFFSET_COUNTS


def test_example_calibrates_the_simulated_paper_compass_and_says_so(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["calibrate", "--example", "-o", "example-cal.json"]) == 0
    out, err = capsys.readouterr()
    assert "SIMULATED recording" in err and "not a real one" in err
    first = out.splitlines()[0]
    assert first.startswith("SIMULATED example, not a real recording") and first.endswith("2000 samples simulated")
    assert "simulated truth: offset 18.5, 18, -43.5 counts" in out
    assert "report written to compasscal-report/index.html" in out
    page = (tmp_path / "compasscal-report" / "index.html").read_text(encoding="utf-8")
    assert "SIMULATED example (the paper&#x27;s compass), not a real recording" in page
    cal = Calibration.load(tmp_path / "example-cal.json")
    assert cal.metadata["source"].startswith("SIMULATED example")
    # the fit recovers the paper's Table 1 hard iron within 4 of its own standard deviations (noise 1.5 counts)
    assert np.all(np.abs(cal.offset - np.array(PAPER_OFFSET_COUNTS)) < 4 * cal.offset_std), cal.offset


def test_example_without_report(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["calibrate", "--example", "--no-report"]) == 0
    assert not (tmp_path / "compasscal-report").exists()


def test_example_refuses_input_options_it_cannot_apply(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["calibrate", "--example", "--axes", "flu", "--units", "uT", "--no-report"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--example simulates its own recording: drop the input option(s) --units, --axes" in err
    assert "\n" not in err
