"""A vehicle method's prediction: the part the recording tells, apart from its assumed terms (issue 20, referee F5).

Known truth: ``simulation.vehicle`` (the turn-only fit with per-sample gravity, the field model exact at the site,
an isotropic sensor, so that no assumed term is wrong) -- the predicted part must match the realised heading error's
spread over seeds; the assumed part must be the stated formula (each term's +-1 sigma change of (offset, W) taken
through the heading gradient); the acceptance judges the predicted part only, as ``calibrate`` does."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from compasscal.core.errors import FitRefused
from compasscal.quality import figures as quality
from compasscal.report.summary import format_calibration
from compasscal.simulation.driving import DRIVE_SITE, simulate_drive
from compasscal.simulation.vehicle import SIM_SITE
from compasscal.vehicle import heading_errors_deg, methods, run_vehicle, simulate_vehicle, steps
from compasscal.vehicle.prediction import vehicle_prediction

SITE = methods.Site(SIM_SITE["lat"], SIM_SITE["lon"], SIM_SITE["alt_km"], SIM_SITE["date"])
SEEDS = 16
ISOTROPIC = np.diag([490.0, 490.0, 490.0])


def _level_var_over_yaw(r: methods.MethodResult, cov: np.ndarray) -> float:
    """Mean over 360 deg of yaw of the level heading variance (rad^2) a covariance of (offset, W) predicts."""
    g = quality.heading_error_gradient(r.matrix, r.field_strength, r.dip_deg, 0.0)
    return float(np.mean(np.einsum("ni,ij,nj->n", g, cov, g)))


def _predicted_cov(r: methods.MethodResult) -> np.ndarray:
    return r.covariance - sum(np.outer(t["delta"], t["delta"]) for t in r.terms.values() if t["kind"] == "assumed")


def test_turn_only_predicted_part_matches_the_realised_spread_over_seeds():
    # level heading error, mean square over yaw (the grid does not matter for a mean over 360 deg) and seeds
    real, pred, worst = [], [], []
    for seed in range(SEEDS):
        s = simulate_vehicle(seed=seed, distortion=ISOTROPIC, n_turn=800, tilt_deg=0.0)
        r = methods.turn_only(steps.prepare("turn", s.recordings["turn"]), SITE)
        assert r.quality["gravity_mode"] == "per-sample"
        real.append(np.mean(np.radians(heading_errors_deg(r.offset, r.matrix, s.truth, n_yaw=72)) ** 2))
        pred.append(_level_var_over_yaw(r, _predicted_cov(r)))
        worst.append(vehicle_prediction(r)["level"])
    ratio = math.sqrt(np.mean(real) / np.mean(pred))
    # the mean square of SEEDS draws of a normal error: chi2 with at least SEEDS degrees of freedom (0.1 % each side)
    lo, hi = math.sqrt(chi2.ppf(0.001, SEEDS) / SEEDS), math.sqrt(chi2.ppf(0.999, SEEDS) / SEEDS)
    assert lo < ratio < hi, (ratio, lo, hi)
    # the stated figure is the worst attitude's: never below the yaw-average
    assert min(w - math.degrees(math.sqrt(p)) for w, p in zip(worst, pred)) >= 0


@pytest.fixture(scope="module")
def mean_frame_fit():
    s = simulate_vehicle(seed=1, distortion=ISOTROPIC, n_turn=800)
    return s, methods.turn_only(steps.prepare("turn", s.recordings["turn"]), SITE, gravity="mean")


@pytest.fixture(scope="module")
def drive_fit():
    """The circles of a simulated drive (``simulation.driving``): the level frame from the gyro's rotation axis."""
    d = simulate_drive(seed=3, circles=1)
    site = methods.Site(DRIVE_SITE["lat"], DRIVE_SITE["lon"], DRIVE_SITE["alt_km"], DRIVE_SITE["date"])
    return d, methods.turn_only(steps.prepare("turn", d.select("standing", "circles")), site)


@pytest.mark.parametrize("which", ["mean_frame_fit", "drive_fit"])
def test_turn_only_assumed_terms_are_the_stated_formula(which, request):
    _, r = request.getfixturevalue(which)
    assert r.quality["gravity_mode"] == "mean level frame"
    pred = vehicle_prediction(r)
    kinds = {k: t["kind"] for k, t in r.terms.items()}
    # the tilt that does not average out is its own term only with the accelerometer's frame: the gyro's rotation
    # axis holds it (vehicle.measured_terms); both fixtures turn at least two full circles. The gyro axis's floor
    # beyond what the turn measured (a MEMS gyro's axis alignment) is assumed
    gyro = r.quality["gravity_info"].get("level_frame_source") == "gyro rotation axis"
    assert {k for k, v in kinds.items() if v == "assumed"} == {"inclination", "z_scale", "field_strength", "site",
                                                                "date"} | ({"gyro_axis_x", "gyro_axis_y"} if gyro
                                                                           else set())
    if gyro:
        info = r.quality["gravity_info"]
        split = math.hypot(r.terms["gyro_axis_x"]["size"], r.terms["level_frame_x"]["size"])
        assert split == pytest.approx(math.radians(info["level_frame_std_deg"]), rel=1e-9)
        assert r.terms["level_frame_x"]["size"] == pytest.approx(math.radians(info["level_frame_measured_std_deg"]))
    # the ground's slope, from the accelerometer's gravity turning with the heading (vehicle.turn_lot), is measured
    assert "lot" in r.quality
    # the standing samples at one heading (the drive stood 20 s before its circles): the heading-coverage term
    standing = which == "drive_fit"
    assert {k for k, v in kinds.items() if v == "measured"} == (
        {"level_frame_x", "level_frame_y", "between_circles_1", "between_circles_2", "lot_slope"}
        | (set() if gyro else {"vehicle_tilt_x", "vehicle_tilt_y"}) | ({"heading_coverage"} if standing else set()))
    # the inclination's change of the Z offset in closed form: Z offset = mean(m_z) - R_h tan(I) (level frame, R_h
    # the horizontal radius in raw units = cos(I) / w_z), so +-sigma_I moves it by R_h sigma_I / cos(I)^2, along the
    # level frame's vertical (body axes)
    frame_down = np.asarray(r.quality["level_frame_down"])
    wz = frame_down @ r.matrix @ frame_down / r.field_strength      # |B| per raw unit along the vertical
    sigma_i = math.radians(r.quality["wmm"]["inclination_std_deg"])
    r_h = math.cos(math.radians(r.dip_deg)) / wz
    expected = r_h * sigma_i / math.cos(math.radians(r.dip_deg)) ** 2
    got = r.terms["inclination"]["delta"][:3]
    assert abs(abs(got @ frame_down) - expected) < 0.02 * expected, (got @ frame_down, expected)
    assert np.linalg.norm(got - (got @ frame_down) * frame_down) < 0.02 * expected
    # each term's heading cost: the worst over yaw of |gradient . delta|; the total: worst of their sum of squares
    names = [t["name"] for t in pred["assumed"]["terms"]]
    for key, tilt in (("level", 0.0), ("tilt30", quality.PREDICTION_TILT_DEG)):
        g = quality.heading_error_gradient(r.matrix, r.field_strength, r.dip_deg, tilt)
        each = {k: (g @ r.terms[k]["delta"]) ** 2 for k in names}
        for t in pred["assumed"]["terms"]:
            assert t[key] == pytest.approx(math.degrees(math.sqrt(each[t["name"]].max())), rel=1e-9)
        total = sum(each.values())
        assert pred["assumed"][key] == pytest.approx(math.degrees(math.sqrt(total.max())), rel=1e-9)
        var = np.einsum("ni,ij,nj->n", g, _predicted_cov(r), g)
        assert pred[key] == pytest.approx(math.degrees(math.sqrt(var.max())), rel=1e-9)
        assert pred["assumed"][f"{key}_with_assumed"] == pytest.approx(
            math.degrees(math.sqrt((var + total).max())), rel=1e-9)
    # and the whole covariance with them is what the method states for its offset
    assert pred["assumed"]["level_with_assumed"] >= pred["level"]


def test_a_site_and_date_from_the_log_are_not_assumed(mean_frame_fit):
    s, _ = mean_frame_fit
    site = methods.Site(SITE.lat_deg, SITE.lon_deg, SITE.alt_km, SITE.date, position_from_log=True,
                        date_from_log=True)
    r = methods.turn_only(steps.prepare("turn", s.recordings["turn"]), site, gravity="mean")
    assert "site" not in r.terms and "date" not in r.terms and "inclination" in r.terms


def test_acceptance_judges_the_predicted_part_only():
    s = simulate_vehicle(seed=0, distortion=ISOTROPIC)
    # a surveyed heading (0.01 deg): the field model, assumed, is then most of the error
    kw = dict(method="known-heading", heading_deg=s.truth["heading_deg"], heading_std_deg=0.01, gain=490.0 / 52.0,
              lat=SITE.lat_deg, lon=SITE.lon_deg, alt_km=SITE.alt_km, date=SITE.date)
    rec = {"vehicle_level": s.recordings["vehicle_level"]}
    pred = run_vehicle(rec, max_heading_error_deg=90.0, **kw).calibration.quality.prediction
    level, assumed = pred.level, pred.assumed["level"]
    assert assumed > 3 * level            # the field model: the assumed part dominates
    assert "heading" not in {t["name"] for t in pred.assumed["terms"]}
    limit = (level + pred.assumed["level_with_assumed"]) / 2
    vr = run_vehicle(rec, max_heading_error_deg=limit, **kw)   # accepted: the assumed part is not judged
    text, summary = vr.text(), format_calibration(vr.calibration)
    assert "assumed, not predicted" in text and "assumed, not predicted" in summary
    assert all(t["term"] in text for t in pred.assumed["terms"])
    with pytest.raises(FitRefused, match="the part from the recordings"):
        run_vehicle(rec, max_heading_error_deg=level / 2, **kw)


def test_the_quality_record_keeps_the_parts():
    s = simulate_vehicle(seed=2, distortion=ISOTROPIC, n_turn=800)
    vr = run_vehicle({"turn": s.recordings["turn"]}, method="turn-only", lat=SITE.lat_deg, lon=SITE.lon_deg,
                     alt_km=SITE.alt_km, date=SITE.date)
    back = type(vr.calibration).from_dict(vr.calibration.to_dict()).quality.prediction
    mine = vr.calibration.quality.prediction
    assert back.level == pytest.approx(mine.level) and back.level_from_parameters == pytest.approx(
        mine.level_from_parameters)
    assert [t["name"] for t in back.assumed["terms"]] == [t["name"] for t in mine.assumed["terms"]]


def test_known_heading_judges_the_given_heading():
    # the given heading is the measurement known-heading calibrates from: its stated 1-sigma is predicted and judged.
    # A heading given 10 deg wrong with --heading-std 10 is refused at the default limit (it was accepted while the
    # heading counted as assumed: predicted 0.03 deg for a 10 deg real error)
    s = simulate_vehicle(seed=3, distortion=ISOTROPIC)
    kw = dict(method="known-heading", heading_deg=s.truth["heading_deg"] + 10.0, heading_std_deg=10.0,
              gain=490.0 / 52.0, lat=SITE.lat_deg, lon=SITE.lon_deg, alt_km=SITE.alt_km, date=SITE.date)
    rec = {"vehicle_level": s.recordings["vehicle_level"]}
    with pytest.raises(FitRefused, match="predicted 1-sigma heading error"):
        run_vehicle(rec, **kw)
    vr = run_vehicle(rec, max_heading_error_deg=90.0, **kw)
    pred = vr.calibration.quality.prediction
    # a heading error moves the offset by the field's rotation: 10 deg of heading, 10 deg predicted (within 5 %)
    assert pred["level_from_given_heading"] == pytest.approx(10.0, rel=0.05)
    assert pred.level >= pred["level_from_given_heading"]
    assert "the given heading (--heading-std)" in vr.text()
