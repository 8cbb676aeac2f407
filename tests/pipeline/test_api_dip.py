"""``compasscal.calibrate(dip_deg=...)``: the site's dip given to the API does what calibrate's --dip-deg does (the
same run, the same check and message, the keyword named), on simulated recordings at a known dip of 45 deg."""

import math

import numpy as np
import pytest

import compasscal
from compasscal.cli.main import main
from compasscal.core.errors import InputError
from compasscal.pipeline import assumed_dip, run_calibration
from compasscal.simulation import simulate

TRUE_DIP = 45.0


@pytest.fixture(scope="module")
def site45():
    return simulate(600, motion="sphere", seed=3, dip_deg=TRUE_DIP).recording


def test_a_given_dip_is_what_a_magnetometer_only_prediction_is_stated_at(site45):
    cal = compasscal.calibrate(site45.mag, units="uT", t=site45.t_s, model="full", dip_deg=-TRUE_DIP)
    pred = cal.quality.prediction
    assert (pred.dip_source, pred.dip_deg, pred.dip_measured) == ("given", TRUE_DIP, False)
    # the run calibrate --dip-deg makes, to the last digit
    mag_only = type(site45)(mag=site45.mag, units="uT", t_s=site45.t_s)
    same = run_calibration(mag_only, model="full", dip_deg=TRUE_DIP).calibration.quality.prediction
    assert (pred.level, pred.tilt30) == (same.level, same.tilt30)
    unmeasured = compasscal.calibrate(site45.mag, units="uT", t=site45.t_s, model="full").quality.prediction
    assert (unmeasured.dip_source, unmeasured.dip_deg) == ("assumed", assumed_dip.DIP_SPAN_DEG[1])
    assert unmeasured.level > pred.level   # stated at 75 deg: heading sees F cos(dip)


def test_a_measured_dip_wins_and_a_far_given_one_is_a_warning(site45):
    cal = compasscal.calibrate(site45, model="full", dip_deg=TRUE_DIP + 15.0)
    pred = cal.quality.prediction
    assert pred.dip_source == "measured" and abs(pred.dip_deg - TRUE_DIP) < 2.0
    assert [w for w in cal.warnings if "measured one is used" in w]
    near = compasscal.calibrate(site45, model="full", dip_deg=TRUE_DIP + 2.0)
    assert not [w for w in near.warnings if "measured one is used" in w]


@pytest.mark.parametrize("bad", [91.0, -90.5, math.nan, math.inf, "45", True])
def test_an_impossible_dip_is_refused_in_the_clis_words_naming_the_keyword(site45, bad, tmp_path, capsys):
    with pytest.raises(InputError) as why:
        compasscal.calibrate(site45.mag, dip_deg=bad)
    text = str(why.value)
    assert text.startswith(f"dip_deg={bad}: ") and "\n" not in text and "accepted: |dip| <= 84.26 deg" in text and "[-90, 90]" not in text
    if isinstance(bad, float):   # the CLI's line, but for how the option is spelled
        path = tmp_path / "mag.csv"
        np.savetxt(path, site45.mag, delimiter=",", header="mx,my,mz", comments="")
        assert main(["calibrate", str(path), "--units", "uT", f"--dip-deg={bad}"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.endswith(text.split(": ", 1)[1]) and f"--dip-deg {bad}: " in err, (err, text)


def test_the_numpy_scalar_a_field_model_gives_is_taken(site45):
    cal = compasscal.calibrate(site45.mag, units="uT", t=site45.t_s, model="full", dip_deg=np.float32(TRUE_DIP))
    assert (cal.quality.prediction.dip_source, cal.quality.prediction.dip_deg) == ("given", TRUE_DIP)
