"""``calibrate --dip-deg``: the site's dip given by the user on a magnetometer-only recording is what the summary and
the calibration file state the prediction at; an impossible value is refused in one line naming the option."""

import json

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.simulation import simulate


@pytest.fixture(scope="module")
def mag_only_csv(tmp_path_factory):
    rec = simulate(600, motion="sphere", seed=3, dip_deg=45.0).recording
    path = tmp_path_factory.mktemp("dip") / "mag.csv"
    rows = np.column_stack([rec.t_s, rec.mag])
    np.savetxt(path, rows, delimiter=",", header="t,mx,my,mz", comments="", fmt="%.9g")
    return path


def test_the_given_dip_is_stated_in_the_summary_and_the_file(mag_only_csv, tmp_path, capsys):
    out_file = tmp_path / "cal.json"
    assert main(["calibrate", str(mag_only_csv), "--units", "uT", "--model", "full", "--dip-deg", "-45",
                 "-o", str(out_file)]) == 0
    out = capsys.readouterr().out
    # -45 given: the magnitude is stated as that, not as if +45 had been given (review L2)
    assert "45 deg given (|--dip-deg|: its sign, the hemisphere" in out and "assumed dip" not in out
    assert "45 deg given (--dip-deg)" not in out
    pred = json.loads(out_file.read_text())["quality"]["predicted_heading_error_deg"]
    assert (pred["dip_source"], pred["dip_deg"], pred["dip_measured"]) == ("given", 45.0, False)
    assert main(["calibrate", str(mag_only_csv), "--units", "uT", "--model", "full", "-o", str(out_file)]) == 0
    out = capsys.readouterr().out
    assert "assumed dip" in out and "--dip-deg" in out   # the advice names the option beside the accelerometer
    assert json.loads(out_file.read_text())["quality"]["predicted_heading_error_deg"]["dip_source"] == "assumed"


@pytest.mark.parametrize("bad", ["91", "-90.5", "nan", "inf"])
def test_an_impossible_dip_is_refused_in_one_line(mag_only_csv, tmp_path, capsys, bad):
    capsys.readouterr()
    out_file = tmp_path / "cal.json"
    code = main(["calibrate", str(mag_only_csv), "--units", "uT", f"--dip-deg={bad}", "-o", str(out_file)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--dip-deg" in err[0] and "Traceback" not in err[0], err
    assert not out_file.exists()
