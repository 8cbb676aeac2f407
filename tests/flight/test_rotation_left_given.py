"""A fit whose model was given without a rotation (--model offsets / scale / iron) still measures the mounting
rotation the flight shows and counts what it leaves (``rotation_left.given_model_left``: the rotation model refitted
on the same samples, the RMS over the flight of the heading difference), the part ``ROTATION_PART`` of its level
figure apart from the parameters', as an auto fit counts a rotation the firmware cannot carry: the advice "refit with
--model scale" cannot hide the rotation that refit leaves. Export names that refit only where its figure can pass."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import compasscal.flight.workflow as workflow
from compasscal.core.errors import CompassCalError
from compasscal.export import ExportOptions, export_calibration
from compasscal.flight.workflow import ROTATION_PART, FlightRefused, flight_prediction, run_flight, to_calibration
from test_workflow_rotation_left import _ardupilot_log, _level_rms_deg, _parameters_part
from _support.shared_data import shared_data


@pytest.fixture
def given(monkeypatch):
    """run_flight with --model ``structure`` on the simulated ArduPilot log of a firmware with custom angles (it
    carries any rotation: the model given, not the firmware, leaves it), (FlightResult | FlightRefused, truth)."""
    def run(seed, mount_deg, structure):
        log, truth = _ardupilot_log(seed, mount_deg, "CUST_ROT_ENABLE")
        monkeypatch.setattr(workflow, "read_flight", lambda path, units=None: log)
        try:
            return run_flight("simulated.bin", structure=structure), truth
        except FlightRefused as err:
            return err, truth
    return run


def test_a_given_iron_model_counts_the_6_deg_mount_it_leaves(given):
    """Seed 0, 6 deg mount, --model iron: before, the figure was the parameters' alone (~0.5 deg) against a true
    2 deg RMS; now the rotation part is counted and the whole is within twice the parameters' part of the truth."""
    result, truth = given(0, 6.0, "iron")
    fit = result.fit if isinstance(result, FlightRefused) else result.compasses[0].fit
    true = _level_rms_deg(fit, truth)
    params = _parameters_part(fit)
    assert fit.prediction_parts[ROTATION_PART] > 1.0
    assert true > 3 * params   # the parameters' part alone (what was stated before) did not see the error
    assert abs(fit.predicted_heading_error_deg - true) <= 2 * params
    if not isinstance(result, FlightRefused):
        pred = result.compasses[0].calibration.quality.predicted_heading_error_deg
        assert pred.level == pytest.approx(fit.predicted_heading_error_deg)
        assert pred.level_from_parameters == pytest.approx(params)
        assert flight_prediction(fit)["level_from_parameters"] == pytest.approx(params)


def test_a_given_model_over_the_limit_with_the_mount_is_refused_naming_the_rotation_model(given):
    refused, truth = given(1, 6.0, "iron")
    assert isinstance(refused, FlightRefused), "a 6 deg mount left by --model iron was accepted"
    assert refused.reason["kind"] == "rotation_firmware_cannot_carry"
    msg = str(refused)
    assert "the model given, iron, fits no rotation" in msg and "--model rotation" in msg
    assert _parameters_part(refused.fit) <= 3.0 < refused.fit.predicted_heading_error_deg


def test_a_given_model_with_no_mount_counts_nothing(given):
    result, _ = given(0, 0.0, "iron")
    fit = result.compasses[0].fit
    assert ROTATION_PART not in fit.prediction_parts


def test_esc_status_scale_refit_counts_the_rotation_export_advised_it_to_leave():
    """px4_esc_status_log.ulg: auto fits rotation + interference (a 2.1 deg mounting rotation); export refuses its
    drop and advises 'refit with --interference no --model scale'. That refit stated 0.77 deg and hid the rotation;
    now it counts what it leaves (1.16 deg RMS over the flight, 1.39 deg in all) and the file says so."""
    path = shared_data("logs/px4_esc_status_log.ulg")
    result = run_flight(path, structure="scale", with_signal=False)
    r = result.compasses[0]
    part = r.fit.prediction_parts[ROTATION_PART]
    pred = r.calibration.quality.predicted_heading_error_deg
    assert 0.5 < part < 3.0
    assert pred.level == pytest.approx(np.hypot(pred.level_from_parameters, part))
    assert pred.level > 1.2 * pred.level_from_parameters
    assert r.calibration.metadata["flight"]["rotation_part_from"] == "rotation_left"


def test_esc_status_export_names_the_refit_only_where_it_can_pass(tmp_path):
    """Export's advice on the rotation fit: at the default 3 deg limit the scale refit (its rotation left, 2.58 deg
    RMS over yaw at the dip export judges at) can pass and is named; at 1 deg it cannot and no refit is named."""
    result = run_flight(shared_data("logs/px4_esc_status_log.ulg"))
    r = result.compasses[0]
    assert r.fit.structure == "rotation"
    cal = to_calibration(r.fit, r.samples, result.log, 0)
    with pytest.raises(CompassCalError) as at_default:
        export_calibration(cal, "px4", tmp_path / "a.params")
    assert "refit with 'compasscal flight --interference no --model scale" in str(at_default.value)
    with pytest.raises(CompassCalError) as tight:
        export_calibration(cal, "px4", tmp_path / "b.params", options=ExportOptions(max_heading_error_deg=1.0))
    assert "refit with 'compasscal" not in str(tight.value) and "a refit without a rotation" in str(tight.value)
    assert not (tmp_path / "a.params").exists() and not (tmp_path / "b.params").exists()
