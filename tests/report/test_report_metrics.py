import json
import math

import numpy as np
import pytest

from compasscal.report import eccentricity, ellipse_axes, flattening, format_report_metrics, report_metrics
from compasscal.report.metrics import (ellipsoid_projection, ellipsoid_section, fit_ellipse,
                                       reference_deviation, turn_deviation)
from compasscal.simulation import PAPER_OFFSET_COUNTS, PAPER_SCALE_COUNTS


def test_circle_has_zero_flattening_and_eccentricity():
    assert flattening(3.0, 3.0) == 0.0
    assert eccentricity(3.0, 3.0) == 0.0
    a, b, _ = ellipse_axes(np.eye(2), 9.0)
    assert a == pytest.approx(3.0) and b == pytest.approx(3.0)


def test_two_to_one_ellipse():
    assert flattening(2.0, 1.0) == pytest.approx(0.5)
    assert eccentricity(2.0, 1.0) == pytest.approx(math.sqrt(3) / 2)
    # the order of the semi-axes does not matter
    assert flattening(1.0, 2.0) == pytest.approx(0.5)
    assert eccentricity(1.0, 2.0) == pytest.approx(math.sqrt(3) / 2)


def test_paper_table1_flattening_is_the_papers_eccentricity():
    # Table 1: X scale 471.5, Y scale 504 -> 1 - 471.5/504 = 0.0645 (the paper prints 0.0626 as "eccentricity")
    assert round(flattening(471.5, 504.0), 4) == 0.0645
    assert round(eccentricity(471.5, 504.0), 3) == 0.353
    a, b, angle = ellipse_axes(np.diag([1 / 471.5 ** 2, 1 / 504.0 ** 2]))
    assert (a, b) == pytest.approx((504.0, 471.5))
    assert angle == pytest.approx(90.0)


def test_ellipse_axes_rotated_and_refuses_non_ellipse():
    th = math.radians(30)
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    Q = R @ np.diag([1 / 25.0, 1 / 4.0]) @ R.T
    a, b, angle = ellipse_axes(Q)
    assert (a, b, angle) == pytest.approx((5.0, 2.0, 30.0))
    with pytest.raises(ValueError):
        ellipse_axes(np.diag([1.0, -1.0]))


def test_fit_recovers_an_ellipse(rng):
    t = rng.uniform(0, 2 * np.pi, 400)
    th = math.radians(-20)
    x0, y0 = 30.0, -12.0
    u, v = 50 * np.cos(t), 35 * np.sin(t)
    x = x0 + u * math.cos(th) - v * math.sin(th) + rng.normal(0, 0.2, t.size)
    y = y0 + u * math.sin(th) + v * math.cos(th) + rng.normal(0, 0.2, t.size)
    e = fit_ellipse(x, y)
    assert e["centre"] == pytest.approx([x0, y0], abs=0.1)
    assert (e["a"], e["b"]) == pytest.approx((50.0, 35.0), abs=0.1)
    assert e["angle_deg"] == pytest.approx(160.0, abs=0.5)
    assert e["flattening"] == pytest.approx(0.3, abs=0.003)
    with pytest.raises(ValueError):
        fit_ellipse([1, 2, 3], [1, 2, 3])


def test_ellipsoid_section_of_the_papers_compass_is_table1():
    W = np.diag(1.0 / np.array(PAPER_SCALE_COUNTS))
    s = ellipsoid_section(PAPER_OFFSET_COUNTS, W, 1.0)
    assert (s["a"], s["b"]) == pytest.approx((504.0, 471.5))
    assert s["centre"] == pytest.approx([18.5, 18.0])
    assert round(s["flattening"], 4) == 0.0645


def test_ellipsoid_projection_matches_the_cloud_extent(rng):
    D = np.array([[1.2, 0.1, 0.05], [0.0, 0.9, -0.1], [0.02, 0.0, 1.05]])
    o = np.array([3.0, -2.0, 1.0])
    d = rng.normal(size=(200_000, 3))
    m = (d / np.linalg.norm(d, axis=1, keepdims=True)) @ D.T + o
    p = ellipsoid_projection(o, np.linalg.inv(D), 1.0, (0, 2))
    # the silhouette's extent along x equals the cloud's
    cx = math.sqrt((p["a"] * math.cos(math.radians(p["angle_deg"]))) ** 2
                   + (p["b"] * math.sin(math.radians(p["angle_deg"]))) ** 2)
    assert m[:, 0].max() - o[0] == pytest.approx(cx, rel=1e-3)


def test_turn_deviation_of_uniform_rotation_and_a_wobble():
    t = np.linspace(0, 60, 3000)
    h = (10 + 12.0 * t) % 360
    r = turn_deviation(h, t)
    assert r["max_deg"] < 1e-9 and r["rate_deg_per_unit"] == pytest.approx(12.0)
    assert r["sweep_deg"] == pytest.approx(720.0)
    r = turn_deviation((h + 5 * np.cos(2 * np.pi * t / 7.5)) % 360, t)  # orthogonal to the line
    assert r["max_deg"] == pytest.approx(5.0, abs=0.2)
    assert r["rms_deg"] == pytest.approx(5 / math.sqrt(2), abs=0.2)


def test_reference_deviation_removes_the_mean_offset(rng):
    ref = rng.uniform(0, 360, 1000)
    h = (ref + 8.65 + rng.normal(0, 0.5, ref.size)) % 360
    r = reference_deviation(h, ref)
    assert r["mean_offset_deg"] == pytest.approx(8.65, abs=0.1)
    assert r["rms_deg"] == pytest.approx(0.5, abs=0.05)


def test_report_metrics_paper(paper_run):
    m = report_metrics(paper_run)
    json.dumps(m, allow_nan=False)
    h = m["horizontal"]
    assert round(h["model_section"]["flattening"], 3) == pytest.approx(0.064, abs=0.0015)
    assert h["before"]["flattening"] == pytest.approx(0.0645, abs=0.003)
    assert h["after"]["flattening"] < 0.01
    assert h["before"]["eccentricity"] == pytest.approx(0.353, abs=0.01)
    assert h["method"].startswith("equatorial band")
    # a full rotation is no turn; the reference (the simulated yaw) differs by the declination after calibration
    assert not m["heading"]["turn"]["applicable"]
    ref = m["heading"]["reference"]
    assert ref["after"]["mean_offset_deg"] == pytest.approx(8.65, abs=0.3)
    assert ref["after"]["rms_deg"] < 1.0 < ref["before"]["rms_deg"]
    text = format_report_metrics(m)
    assert "flattening 1-b/a" in text and "eccentricity" in text and "heading vs reference" in text


def test_report_metrics_turn(turn_run):
    m = report_metrics(turn_run)
    turn = m["heading"]["turn"]
    assert turn["applicable"], turn["why"]
    assert turn["after"]["max_deg"] < 2.0
    assert turn["before"]["max_deg"] > 3 * turn["after"]["max_deg"]
    assert turn["after"]["sweep_deg"] == pytest.approx(720.0, rel=0.05)
    assert m["horizontal"]["method"].startswith("x-y projection")
    assert m["horizontal"]["after"]["flattening"] < m["horizontal"]["before"]["flattening"]
    assert "turn: deviation from uniform  max" in format_report_metrics(m)
