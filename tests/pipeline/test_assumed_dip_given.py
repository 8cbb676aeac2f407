"""The site's dip given by the user (``calibrate --dip-deg``, ``run_calibration(dip_deg=...)``) where the recording
does not measure one: the prediction is stated and judged at it, as at a measured dip, instead of the upper end of
``assumed_dip.DIP_SPAN_DEG``; where the recording measures the dip the measured one is used, and a given one far from
it is warned about. Known truth: simulated magnetometer-only shots and recordings at a dip of 45 deg."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from compasscal.core.errors import InputError
from compasscal.data.calibration import Calibration
from compasscal.estimators import full
from compasscal.pipeline import assumed_dip
from compasscal.pipeline.judge import judge
from compasscal.pipeline.prediction import complete_prediction
from compasscal.pipeline.run import run_calibration
from compasscal.simulation import simulate
from test_prediction_dip import realised_deg
from test_prediction_fewshots import magcal_shots

TRUE_DIP = 45.0


def _stated(fit, rec):
    """judge's prediction on ``rec``, completed (no measured parts): the stated worst figure, and the record (on a
    copy of ``fit``: judge widens the covariance it hands out in place)."""
    fit = replace(fit, covariance=fit.covariance.copy())
    pred = judge(fit, rec, 1e9).quality["predicted_heading_error_deg"]
    out = complete_prediction(pred, fit.matrix, fit.covariance, fit.field_strength, "sensor", None, [])
    return max(out["level"], out["tilt30"]), out


def test_a_given_dip_predicts_as_a_measured_one_and_covers_the_realised_error():
    # 14 magcal-style shots, white noise, no accelerometer, a site at 45 deg: the parameter error is known (truth),
    # its worst heading error at 45 deg is the realised one. Given 45 deg, the statement is exactly that of a fit
    # that measured 45 deg (a fit's own dip, as full-accel's), and it exceeds half the realised error as often as
    # a measured dip's statement does at its own dip (a fit that measured 60 deg, against the realised error at 60:
    # the baseline of test_prediction_dip), within 3 binomial sigma. Without it the statement is at 75 deg, larger on every seed.
    over_given, over_measured60 = [], []
    for seed in range(150):
        rec, D, o = magcal_shots(seed, gain=0.0)
        fit = full.fit(rec.mag)
        given = replace(rec, metadata={assumed_dip.GIVEN_DIP: TRUE_DIP})
        stated, out = _stated(fit, given)
        at_measured, measured = _stated(replace(fit, dip_deg=TRUE_DIP), rec)
        assumed, at75 = _stated(fit, rec)
        assert out["dip_deg"] == measured["dip_deg"] == TRUE_DIP and at75["dip_deg"] == assumed_dip.DIP_SPAN_DEG[1]
        assert (out["dip_source"], measured["dip_source"], at75["dip_source"]) == ("given", "measured", "assumed")
        assert "assumed_dip" not in out and "assumed_dip" not in measured and "assumed_dip" in at75
        assert stated == pytest.approx(at_measured, rel=1e-12) and stated < assumed
        at60, _ = _stated(replace(fit, dip_deg=60.0), rec)
        over_given.append(realised_deg(fit, D, o, TRUE_DIP) > 2 * stated)
        over_measured60.append(realised_deg(fit, D, o, 60.0) > 2 * at60)
    p60 = float(np.mean(over_measured60))
    band = 3.0 * math.sqrt(max(p60 * (1 - p60), 0.01) / len(over_measured60))
    print(f"realised > 2x stated: given {TRUE_DIP:g} deg {np.mean(over_given):.3f}, measured 60 deg {p60:.3f}")
    assert abs(np.mean(over_given) - p60) <= band, (np.mean(over_given), p60)


@pytest.fixture(scope="module")
def site45():
    return simulate(600, motion="sphere", seed=3, dip_deg=TRUE_DIP).recording


def test_the_calibration_file_records_where_the_dip_comes_from(site45):
    mag_only = type(site45)(mag=site45.mag, units=site45.units, t_s=site45.t_s)
    runs = {d: run_calibration(mag_only, model="full", dip_deg=d).calibration for d in (None, TRUE_DIP, -TRUE_DIP)}
    for d, cal in runs.items():
        pred = Calibration.from_dict(json.loads(json.dumps(cal.to_dict()))).quality.prediction
        if d is None:
            assert (pred.dip_source, pred.dip_deg, pred.dip_measured) == ("assumed", assumed_dip.DIP_SPAN_DEG[1], False)
            assert pred.assumed_dip
        else:   # the sign of the inclination (the hemisphere) does not change what heading sees
            assert (pred.dip_source, pred.dip_deg, pred.dip_measured) == ("given", TRUE_DIP, False)
            assert not pred.assumed_dip and pred.level == runs[TRUE_DIP].quality.prediction.level
            assert cal.quality.dip_given_deg == TRUE_DIP
    # the figure at 45 deg is smaller than the one at the span's upper end, by about cos 75 / cos 45 (the
    # parameter part scales as 1 / cos(dip), the span's own 45-deg figure is the same statement's)
    ratio = runs[None].quality.prediction.level / runs[TRUE_DIP].quality.prediction.level
    cos_ratio = math.cos(math.radians(TRUE_DIP)) / math.cos(math.radians(assumed_dip.DIP_SPAN_DEG[1]))
    assert 0.8 * cos_ratio < ratio < 1.2 * cos_ratio, (ratio, cos_ratio)
    assert runs[TRUE_DIP].quality.prediction.level == pytest.approx(
        runs[None].quality.prediction.assumed_dip["level"][0], rel=0.2)


def test_a_measured_dip_wins_and_a_far_given_one_is_warned_about(site45):
    near = run_calibration(site45, model="full", dip_deg=TRUE_DIP + 2.0)
    far = run_calibration(site45, model="full", dip_deg=TRUE_DIP + 15.0)
    for run in (near, far):
        pred = run.calibration.quality.prediction
        assert pred.dip_source == "measured" and abs(pred.dip_deg - TRUE_DIP) < 2.0
    warned = [n for n in far.notes if "dip given" in n]
    assert len(warned) == 1 and "(60 deg) differs from the 4" in warned[0] and "measured one is used" in warned[0]
    assert "--dip-deg" not in warned[0]   # an API caller gave dip_deg=: the warning names no CLI option
    assert not [n for n in near.notes if "dip given" in n]


@pytest.mark.parametrize("bad", [91.0, -90.5, math.nan, math.inf])
def test_an_impossible_dip_is_refused_in_one_line(site45, bad):
    with pytest.raises(InputError, match="--dip-deg") as why:
        run_calibration(site45, model="full", dip_deg=bad)
    assert "\n" not in str(why.value) and "accepted: |dip| <= 84.26 deg" in str(why.value)


def test_a_refusal_on_an_unmeasured_dip_names_the_option(site45):
    from compasscal.core.errors import FitRefused

    mag_only = type(site45)(mag=site45.mag, units=site45.units, t_s=site45.t_s)
    with pytest.raises(FitRefused) as assumed:
        run_calibration(mag_only, model="full", max_heading_error_deg=0.01)
    assert "--dip-deg" in str(assumed.value) and "accelerometer" in str(assumed.value)
    with pytest.raises(FitRefused) as given:
        run_calibration(mag_only, model="full", max_heading_error_deg=0.01, dip_deg=TRUE_DIP)
    assert "not measured" not in str(given.value)


def test_a_given_dip_of_zero_is_stated_at_zero_not_at_the_default(site45):
    # reviewer5: `dip or DEFAULT_DIP_DEG` took a given 0 deg (the magnetic equator) for "none" and stated it at 60
    mag_only = type(site45)(mag=site45.mag, units=site45.units, t_s=site45.t_s)
    pred = run_calibration(mag_only, model="full", dip_deg=0.0).calibration.quality.prediction
    assert (pred.dip_source, pred.dip_deg) == ("given", 0.0)


def test_a_recording_handed_back_by_a_run_carries_no_given_dip_into_the_next(site45):
    # reviewer5: the given dip rode in the returned recording's metadata into a later run without --dip-deg
    mag_only = type(site45)(mag=site45.mag, units=site45.units, t_s=site45.t_s)
    first = run_calibration(mag_only, model="full", dip_deg=TRUE_DIP)
    again = run_calibration(first.recording, model="full").calibration.quality.prediction
    assert (again.dip_source, again.dip_deg) == ("assumed", assumed_dip.DIP_SPAN_DEG[1])


def test_export_costs_a_rotation_at_the_dip_the_prediction_is_stated_at(site45):
    # reviewer5: export read the prediction's dip only where measured, so an assumed or given one fell back to 60
    from compasscal.export.rotation import calibration_dip_deg
    mag_only = type(site45)(mag=site45.mag, units=site45.units, t_s=site45.t_s)
    for d, expected in ((None, assumed_dip.DIP_SPAN_DEG[1]), (TRUE_DIP, TRUE_DIP)):
        cal = run_calibration(mag_only, model="full", dip_deg=d).calibration
        loaded = Calibration.from_dict(json.loads(json.dumps(cal.to_dict())))
        assert calibration_dip_deg(loaded) == expected
