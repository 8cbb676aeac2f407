"""Degenerate data give a skipped metric with its reason, never a LinAlgError (issue 13)."""

from types import SimpleNamespace

import numpy as np

from compasscal.calibration import Calibration
from compasscal.report import format_report_metrics, report_metrics
from compasscal.report.metrics import turn_deviation
from compasscal.recording import Recording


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
