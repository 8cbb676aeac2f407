"""``-q`` means the same in every command: nothing on standard error but a failure's one line, and nothing on
standard output when the results went to a file or a document (a summary that is the only output is printed, as
``calibrate -q`` without -o prints it: tests/cli/test_calibrate_quiet.py)."""

from __future__ import annotations

import json

import pytest

from compasscal.cli.main import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("quiet")
    assert main(["simulate", "--scenario", "flight", "-n", "6000", "--seed", "3", "-o", str(tmp / "fl.csv"), "-q"]) == 0
    # the field of test_heading_quiet's site (compasscal field --lat 47.4 --lon 8.5 --date 2026-06-01: 48.4 uT, dip
    # 63.5 deg), which heading checks every sample against (refused from half of them disturbed on)
    assert main(["simulate", "--motion", "sphere", "-n", "1500", "--seed", "4", "--field-strength", "48.4", "--dip",
                 "63.5", "-o", str(tmp / "rec.csv"), "-q"]) == 0
    assert main(["calibrate", str(tmp / "rec.csv"), "-o", str(tmp / "cal.json"), "-q"]) == 0
    assert main(["simulate", "--scenario", "vehicle", "--seed", "5", "-o", str(tmp / "veh"), "-q"]) == 0
    return tmp


def test_flight_quiet_prints_nothing_and_writes_the_same_calibration(files, tmp_path, capsys):
    capsys.readouterr()
    base = ["flight", str(files / "fl.csv"), "--date", "2026-06-01"]
    assert main(base + ["-o", str(tmp_path / "q.json"), "-q"]) == 0
    assert capsys.readouterr() == ("", "")
    assert main(base + ["-o", str(tmp_path / "loud.json")]) == 0
    assert "held-back residual" in capsys.readouterr().out
    assert json.loads((tmp_path / "q.json").read_text())["offset"] == \
        json.loads((tmp_path / "loud.json").read_text())["offset"]
    # --json -q: the document is what was asked for, and all there is
    assert main(base + ["-o", str(tmp_path / "j.json"), "--json", "-q"]) == 0
    out, err = capsys.readouterr()
    assert err == "" and json.loads(out)["offset"] == json.loads((tmp_path / "q.json").read_text())["offset"]


def test_heading_quiet(files, tmp_path, capsys):
    capsys.readouterr()
    base = ["heading", str(files / "rec.csv"), "--cal", str(files / "cal.json"), "--lat", "47.4", "--lon", "8.5",
            "--date", "2026-06-01"]
    assert main(base + ["-o", str(tmp_path / "h.csv"), "-q"]) == 0
    assert capsys.readouterr() == ("", "") and (tmp_path / "h.csv").stat().st_size > 0
    assert main(base + ["-q"]) == 0     # no file asked for: the summary is the output
    out, err = capsys.readouterr()
    assert "declination" in out and err == ""


def test_vehicle_quiet(files, tmp_path, capsys):
    capsys.readouterr()
    assert main(["vehicle", str(files / "veh.plan.toml"), "-o", str(tmp_path / "v.json"), "-q"]) == 0
    assert capsys.readouterr() == ("", "") and (tmp_path / "v.json").exists()
