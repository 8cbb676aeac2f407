"""The dip a prediction assumes where the recording does not measure it (issue 20, lead note: an assumed term is
stated apart, never counted as predicted): the parameter part over ``assumed_dip.DIP_SPAN_DEG``, against simulated
truth at a dip other than the one assumed."""

import math

import numpy as np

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


def test_an_assumed_dip_is_stated_apart_over_its_span():
    fit, pred, _, _ = _fit(0)
    assert pred["dip_deg_assumed"] == DEFAULT_DIP_DEG
    out = _complete(fit, pred)
    span = out["assumed_dip"]
    assert span["span_deg"] == list(assumed_dip.DIP_SPAN_DEG) and span["how_to_measure"]
    for key in ("level", "tilt30"):
        lo, hi = span[f"{key}_from_parameters"]
        exact = [quality.predicted_heading_error_deg(fit.matrix, fit.covariance, fit.field_strength, d)[key]
                 for d in assumed_dip.DIP_SPAN_DEG]
        assert np.allclose([lo, hi], exact, rtol=1e-12)
        assert lo < pred[f"{key}_from_parameters"] < hi
    # never counted: the predicted figures are those of a recording whose dip was measured at the same value
    measured = _complete(fit, pred, dip_measured=True)
    assert "assumed_dip" not in measured
    assert (out["level"], out["tilt30"]) == (measured["level"], measured["tilt30"])


def test_a_dip_measured_elsewhere_than_the_default_is_not_stated_as_assumed():
    fit, pred, _, _ = _fit(1)
    assert "assumed_dip" not in _complete(fit, dict(pred, dip_deg_assumed=66.5))


def test_the_span_predicts_a_site_at_its_high_end():
    # 14 magcal-style shots, white noise, the site's true dip at the span's high end (75 deg): the prediction at the
    # assumed 60 deg leaves the worst realised error above twice it on about half the seeds (measured: 0.50 of 300;
    # 0.15 at a true dip of 60); the span's figure at 75 deg, as at the true dip, on no more than the 60-deg share
    high = assumed_dip.DIP_SPAN_DEG[1]
    over_assumed, over_span, over_true60 = [], [], []
    for seed in range(150):
        fit, pred, D, o = _fit(seed)
        W = np.linalg.inv(D)
        d = np.concatenate([fit.offset - o, (fit.matrix * np.cbrt(np.linalg.det(W) / np.linalg.det(fit.matrix))
                                             - W).ravel()])

        def realised(dip):
            G = np.concatenate([quality.heading_error_gradient(fit.matrix, F, dip, t)
                                for t in (0.0, quality.PREDICTION_TILT_DEG)])
            return math.degrees(float(np.max(np.abs(G @ d))))

        stated60 = max(pred["level_from_parameters"], pred["tilt30_from_parameters"])
        stated_high = max(v[1] for k, v in _complete(fit, pred)["assumed_dip"].items() if k.endswith("parameters"))
        over_assumed.append(realised(high) > 2 * stated60)
        over_span.append(realised(high) > 2 * stated_high)
        over_true60.append(realised(DEFAULT_DIP_DEG) > 2 * stated60)
    p60 = float(np.mean(over_true60))
    band = 3.0 * math.sqrt(p60 * (1 - p60) / len(over_true60))
    assert np.mean(over_span) <= p60 + band, (np.mean(over_span), p60)
    assert np.mean(over_assumed) > p60 + band, (np.mean(over_assumed), p60)
