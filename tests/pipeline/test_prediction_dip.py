"""The dip a prediction assumes where the recording does not measure it (issue 20, lead note: an assumed term is
stated apart, never counted as predicted; referee M1): the figures stated at ``assumed_dip.DIP_SPAN_DEG``'s upper
end, the whole prediction over the span apart, against simulated truth at a dip other than the one assumed."""

import json
import math

import numpy as np
import pytest

from compasscal.core.limits import DEFAULT_DIP_DEG
from compasscal.estimators import full
from compasscal.pipeline import assumed_dip
from compasscal.pipeline.judge import judge
from compasscal.pipeline.prediction import complete_prediction
from compasscal.quality import figures as quality
from test_prediction_fewshots import F, magcal_shots


def _fit(seed: int):
    rec, D, o = magcal_shots(seed, gain=0.0)
    fit = full.fit(rec.mag)
    q = judge(fit, rec, 1e9).quality   # no accelerometer: the dip is assumed
    return fit, q["predicted_heading_error_deg"], D, o


def _complete(fit, pred, dip_measured=None):
    return complete_prediction(pred, fit.matrix, fit.covariance, fit.field_strength, "sensor", None, [],
                               dip_measured=dip_measured)


def realised_deg(fit, D, o, dip):
    """The worst heading error (deg, level and at 30 deg tilt) at ``dip`` of ``fit``'s parameter error against the
    simulated truth (distortion ``D``, offset ``o``; W compared at the fit's scale)."""
    W = np.linalg.inv(D)
    d_par = np.concatenate([fit.offset - o, (fit.matrix * np.cbrt(np.linalg.det(W) / np.linalg.det(fit.matrix))
                                             - W).ravel()])
    G = np.concatenate([quality.heading_error_gradient(fit.matrix, F, dip, t)
                        for t in (0.0, quality.PREDICTION_TILT_DEG)])
    return math.degrees(float(np.max(np.abs(G @ d_par))))


def test_an_assumed_dip_is_stated_apart_over_its_span():
    fit, pred, _, _ = _fit(0)
    hi_dip = assumed_dip.DIP_SPAN_DEG[1]
    # judge states an unmeasured dip's figures at the span's upper end, and says it is not measured
    assert pred["dip_deg_assumed"] == hi_dip and pred["dip_measured"] is False
    out = _complete(fit, pred)
    span = out["assumed_dip"]
    assert span["span_deg"] == list(assumed_dip.DIP_SPAN_DEG) and span["how_to_measure"]
    assert span["dips_deg"] == [assumed_dip.DIP_SPAN_DEG[0], DEFAULT_DIP_DEG, hi_dip]
    for key in ("level", "tilt30"):
        lo, hi = span[f"{key}_from_parameters"]
        exact = [quality.predicted_heading_error_deg(fit.matrix, fit.covariance, fit.field_strength, d)[key]
                 for d in assumed_dip.DIP_SPAN_DEG]
        assert np.allclose([lo, hi], exact, rtol=1e-12)
        assert lo < hi == pytest.approx(pred[f"{key}_from_parameters"], rel=1e-12)
    # no chosen dip inside the span: the predicted figures are those of a recording whose dip was measured at the
    # span's upper end, and the span's middle those of one measured at the default
    at_high = _complete(fit, dict(pred, dip_measured=True), dip_measured=True)
    at_mid = _complete(fit, dict(pred, dip_deg_assumed=DEFAULT_DIP_DEG, dip_measured=True), dip_measured=True)
    assert "assumed_dip" not in at_high and "assumed_dip" not in at_mid
    assert out["dip_deg"] == hi_dip and out["dip_measured"] is False and "dip_deg_assumed" not in out
    assert at_mid["dip_deg"] == DEFAULT_DIP_DEG and at_mid["dip_measured"] is True
    for key in ("level", "tilt30"):
        assert out[key] == at_high[key] and span[key][2] == at_high[key]
        assert span[key][1] == pytest.approx(at_mid[key], rel=1e-12)
        assert span[key][0] < span[key][1] < span[key][2]


def test_a_dip_measured_elsewhere_than_the_default_is_not_stated_as_assumed():
    fit, pred, _, _ = _fit(1)
    out = _complete(fit, dict(pred, dip_deg_assumed=66.5, dip_measured=True))
    assert "assumed_dip" not in out and out["dip_deg"] == 66.5 and out["dip_measured"] is True
    # a file of an earlier version (no dip_measured): a dip other than the default is taken as measured
    legacy = {k: v for k, v in pred.items() if k != "dip_measured"}
    assert "assumed_dip" not in _complete(fit, dict(legacy, dip_deg_assumed=66.5))
    assert "assumed_dip" in _complete(fit, dict(legacy, dip_deg_assumed=DEFAULT_DIP_DEG))


def test_the_stated_figure_holds_at_every_dip_of_the_span():
    # 14 magcal-style shots, white noise, no accelerometer. The parameter error is known (simulated truth); its
    # worst heading error at a site's dip d is realised(d). Stated at the default 60 deg, a site at 75 deg realised
    # more than twice the statement on about half the seeds (measured on main: 0.50 of 300; 0.15 at a true dip of
    # 60). Stated at the span's upper end (what judge and the prediction now state), the share above twice it at
    # every dip of the span is no more than a measured dip's at its own dip (60 deg: the statement at 60 against
    # the realised at 60), within 3 binomial sigma
    dips = (assumed_dip.DIP_SPAN_DEG[0], DEFAULT_DIP_DEG, assumed_dip.DIP_SPAN_DEG[1])
    over = {d: [] for d in dips}
    over_measured60, over_at60_true75 = [], []
    for seed in range(150):
        fit, pred, D, o = _fit(seed)

        def realised(dip):
            return realised_deg(fit, D, o, dip)

        out = _complete(fit, pred)
        stated = max(out["level"], out["tilt30"])
        at60 = quality.predicted_heading_error_deg(fit.matrix, fit.covariance, F, DEFAULT_DIP_DEG)
        stated60 = max(at60["level"], at60["tilt30"])
        for d in dips:
            over[d].append(realised(d) > 2 * stated)
        over_measured60.append(realised(DEFAULT_DIP_DEG) > 2 * stated60)
        over_at60_true75.append(realised(dips[2]) > 2 * stated60)
    p60 = float(np.mean(over_measured60))
    band = 3.0 * math.sqrt(max(p60 * (1 - p60), 0.01) / len(over_measured60))
    for d in dips:
        assert np.mean(over[d]) <= p60 + band, (d, np.mean(over[d]), p60)
    assert np.mean(over_at60_true75) > p60 + band, (np.mean(over_at60_true75), p60)


def test_the_calibration_file_says_which_dip_and_whether_measured_and_old_files_still_load():
    # referee L6: the old key held a measured dip as often as an assumed one (magcal_fixture_bh: -66.06)
    from pathlib import Path

    from compasscal.data.calibration import Calibration
    from compasscal.pipeline.run import run_calibration
    from compasscal.simulation import simulate

    rec = simulate(600, motion="sphere", seed=3, dip_deg=67.0).recording
    for with_accel in (True, False):
        r = rec if with_accel else type(rec)(mag=rec.mag, units=rec.units, t_s=rec.t_s)
        cal = run_calibration(r, model="full").calibration
        again = Calibration.from_dict(json.loads(json.dumps(cal.to_dict())))
        pred = again.quality.prediction
        assert pred.dip_measured is with_accel and pred.dip_deg_assumed is None
        if with_accel:
            assert abs(pred.dip_deg - 67.0) < 2.0
        else:
            assert pred.dip_deg == assumed_dip.DIP_SPAN_DEG[1]
    old = json.loads((Path(__file__).parents[1] / "data" / "fixtures" / "compasscal1_full_v0.json").read_text())
    pred = Calibration.from_dict(old).quality.prediction
    assert pred.dip_deg_assumed == DEFAULT_DIP_DEG and pred.dip_measured is None and pred.dip_deg is None
