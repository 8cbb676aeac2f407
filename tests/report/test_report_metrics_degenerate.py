"""Degenerate data give a skipped metric with its reason, never a LinAlgError (issue 13)."""

from types import SimpleNamespace

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.report import format_report_metrics, report_metrics
from compasscal.report.metrics import turn_deviation
from compasscal.data.recording import Recording


def test_constant_time_axis_gives_no_turn_line(rng):
    out = turn_deviation(rng.uniform(0, 360, 50), np.full(50, 5.0))
    assert out["rms_deg"] is None and out["n"] == 50


def test_singular_matrix_skips_the_ellipse_metrics(rng):
    cal = Calibration(offset=np.zeros(3), matrix=np.diag([1.0, 1.0, 0.0]), field_strength=50.0, units="uT",
                      model="full")
    rec = Recording(mag=rng.normal(size=(200, 3)) * 50, units="uT", t_s=np.full(200, 1.0))
    metrics = report_metrics(SimpleNamespace(calibration=cal, recording=rec))
    assert metrics["horizontal"]["model_section"] is None and "degenerate" in metrics["horizontal"]["method"]
    assert metrics["heading"]["turn"]["after"]["rms_deg"] is None
    assert "n/a" in format_report_metrics(metrics)


def test_no_finite_calibrated_sample_leaves_the_residual_empty():
    cal = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="sphere")
    rec = Recording(mag=np.full((20, 3), np.nan), units="uT")
    metrics = report_metrics(SimpleNamespace(calibration=cal, recording=rec))
    assert metrics["residual"]["std"] is None
    assert "n/a" in format_report_metrics(metrics)


def test_sample_noise_of_the_heading_is_the_noise_over_the_horizontal_field():
    # a calibrated field of 50 uT at 60 deg dip (horizontal 25 uT) with 0.25 uT of noise per axis: a heading
    # compared sample by sample scatters by 0.25 / 25 rad = 0.57 deg, whatever the calibration
    from compasscal.report.metrics import heading_noise_deg

    rng = np.random.default_rng(3)
    n = 20_000
    yaw = rng.uniform(0, 2 * np.pi, n)
    dip = np.radians(60.0)
    b = 50.0 * np.column_stack([np.cos(dip) * np.cos(yaw), np.cos(dip) * np.sin(yaw), np.full(n, np.sin(dip))])
    accel = np.tile([0.0, 0.0, -9.81], (n, 1))
    noisy = b + rng.normal(0.0, 0.25, (n, 3))
    expected = np.degrees(0.25 / 25.0)
    # the radial residual's sigma and the horizontal field are estimated: 2 % covers both for 20k samples
    assert heading_noise_deg(noisy, accel, 50.0) == pytest.approx(expected, rel=0.02)
    assert heading_noise_deg(noisy, None, 50.0) == pytest.approx(expected, rel=0.02)
    assert heading_noise_deg(noisy[:5], accel[:5], 50.0) is None  # too few samples to say
