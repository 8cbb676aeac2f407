"""A vehicle method's parts of the predicted heading error are those at the yaw its figure is worst at, so that they
add to it in quadrature, level and at 30 deg tilt (referee L2: each part its own worst over yaw summed to 10.02 deg
for 9.78 printed on vn100 level, 13.09 for 12.15 at 30 deg tilt).

Known truth: the predicted covariance is the parameters' plus each measured term's outer products, so at any one
attitude the parts' variances sum to the figure's exactly; what the user reads must add within its rounding."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from _support.printed_parts import assert_adds_up, parts
from _support.shared_data import shared_data

from compasscal.quality import figures as quality
from compasscal.simulation.vehicle import SIM_SITE
from compasscal.vehicle import run_vehicle, simulate_vehicle
from compasscal.vehicle.common import MethodResult
from compasscal.vehicle.prediction import prediction_lines, term, vehicle_prediction

FIGURE = re.compile(r"level (\S+) deg, at 30 deg tilt (\S+) deg")
#: the measured terms of the synthetic result and the part each is stated in
TERMS = {"between_circles_0": "between_circles", "between_circles_1": "between_circles",
         "heading_coverage": "heading_coverage", "level_frame_x": "level_frame", "level_frame_y": "level_frame"}


def _synthetic(seed: int) -> MethodResult:
    """A result whose covariance is a random parameter covariance plus five measured terms (a change of (offset, W)
    at +1 sigma each) and one assumed term."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(12, 12)) * 0.01
    terms = {k: term(rng.normal(size=12) * 0.02, "measured", 1.0, "deg", k) for k in TERMS}
    terms["site"] = term(rng.normal(size=12) * 0.02, "assumed", 1.0, "km", "the site")
    cov = a @ a.T + sum(np.outer(t["delta"], t["delta"]) for t in terms.values())
    return MethodResult(method="turn-only", offset=np.zeros(3), matrix=np.eye(3) + rng.normal(size=(3, 3)) * 0.05,
                        field_strength=1.0, units="uT", frame="sensor", offset_cov=cov[:3, :3], covariance=cov,
                        dip_deg=60.0, terms=terms)


@pytest.mark.parametrize("seed", range(5))
def test_the_parts_are_at_the_yaw_the_figure_is_worst_at(seed):
    r = _synthetic(seed)
    pred = vehicle_prediction(r)
    predicted = r.covariance - np.outer(r.terms["site"]["delta"], r.terms["site"]["delta"])
    for key, tilt in (("level", 0.0), ("tilt30", quality.PREDICTION_TILT_DEG)):
        g = quality.heading_error_gradient(r.matrix, r.field_strength, r.dip_deg, tilt)
        var = np.einsum("ni,ij,nj->n", g, predicted, g)
        worst = int(np.argmax(var))
        assert pred[key] == pytest.approx(math.degrees(math.sqrt(var[worst])), rel=1e-9)
        names = ("parameters", "between_circles", "heading_coverage", "level_frame")
        assert math.hypot(*(pred[f"{key}_from_{n}"] for n in names)) == pytest.approx(pred[key], rel=1e-9)
        # each part is its variance at that attitude (not its own worst over yaw)
        for n in ("between_circles", "heading_coverage", "level_frame"):
            at = sum((g[worst] @ r.terms[k]["delta"]) ** 2 for k, part in TERMS.items() if part == n)
            assert pred[f"{key}_from_{n}"] == pytest.approx(math.degrees(math.sqrt(at)), rel=1e-9)


def _check_lines(lines: list[str]) -> None:
    level, tilt30 = FIGURE.search(lines[0]).groups()
    row = next(line for line in lines if line.startswith("  of which"))
    assert "level / 30 deg tilt, adding in quadrature: " in row, row
    at_level, at_tilt = parts(row.split("; judged against")[0], 2)
    assert_adds_up(at_level, level)
    assert_adds_up(at_tilt, tilt30)


def test_simulated_turn_only_lines_add_up():
    s = simulate_vehicle(seed=2, n_turn=800)
    vr = run_vehicle({"turn": s.recordings["turn"]}, method="turn-only", max_heading_error_deg=90.0,
                     lat=SIM_SITE["lat"], lon=SIM_SITE["lon"], alt_km=SIM_SITE["alt_km"], date=SIM_SITE["date"])
    _check_lines(prediction_lines(vr.calibration.quality.prediction, 90.0))


def test_vn100_lines_add_up():
    """The referee's case (a judging recording: a check of what is printed, no threshold rests on it)."""
    from compasscal.io import read_recording

    rec = read_recording(shared_data("real/vn100_car_circles_aryaman.csv"), units="gauss")
    vr = run_vehicle({"turn": rec}, method="turn-only", max_heading_error_deg=20.0, lat=42.339, lon=-71.089,
                     date="2024-03-01", field_model="igrf14")
    _check_lines(prediction_lines(vr.calibration.quality.prediction, 20.0))
