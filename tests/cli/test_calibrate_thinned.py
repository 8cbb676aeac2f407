"""``compasscal calibrate`` on a recording longer than MAX_FIT_SAMPLES: thinned, and the user is told so."""

import json

import compasscal.cli.calibrate as calibrate_cli
from compasscal.cli.main import main


def test_a_long_recording_is_thinned_and_says_so(tmp_path, monkeypatch, capsys):
    rec = tmp_path / "long.csv"
    assert main(["simulate", "-n", "6000", "--seed", "2", "-o", str(rec)]) == 0
    capsys.readouterr()
    monkeypatch.setattr(calibrate_cli, "MAX_FIT_SAMPLES", 2000)
    out = tmp_path / "cal.json"
    assert main(["calibrate", str(rec), "-o", str(out)]) == 0
    said = capsys.readouterr().out
    first = said.splitlines()[0]
    assert first.startswith(f"{rec}: 6000 samples read, ") and "of them fitted (at most 2000 are)" in first
    doc = json.loads(out.read_text())
    assert doc["quality"]["n_rows_read"] == 6000
    kept = doc["quality"]["n_input_samples"]
    assert 2000 / 1.19 <= kept <= 2000
    warnings = " ".join(doc["warnings"])
    assert f"fitted on {kept} of the 6000 rows read" in warnings
    # the timing against the gyro is not measured on irregularly spaced rows, and the prediction says so
    assert "not measured on a thinned recording" in warnings
    assert "mag_lag_s" not in doc["quality"]
