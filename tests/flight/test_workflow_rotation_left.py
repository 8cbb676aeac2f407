"""``run_flight`` counts the mounting rotation the log's firmware cannot carry in the predicted heading error.

A simulated flight with a mounting rotation, seen as an ArduPilot log of external compass 0 (COMPASS_ORIENT 0):
where the log's parameters show no custom rotation, the rotation model is scored but no candidate
(``workflow.not_expressible``) and the calibration written (iron or offsets) leaves the rotation in the heading.
The flight measures what it leaves (``workflow.rotation_left``: the RMS over the flight of the heading difference
between the written model and the better-fitting rotation model) and counts it as the part
``workflow.ROTATION_PART`` of the predicted error, so --max-heading-error decides; the truth is the written
calibration's RMS heading error over 36 level headings, the figure flight's prediction is of."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import compasscal.flight.workflow as workflow
from compasscal.cli.main import main
from compasscal.core.limits import MAX_HEADING_ERROR_DEG
from compasscal.flight import simulated_log
from compasscal.flight.workflow import ROTATION_PART, FlightRefused, flight_prediction, run_flight
from compasscal.io.log import Firmware
from compasscal.simulation.flight import simulate_flight


def _ardupilot_log(seed: int, mount_deg: float, custom: str | None):
    """(FlightLog, truth): the simulated flight as an ArduPilot log whose parameters hold ``custom`` (a custom
    rotation parameter's name; None: a firmware with only the orientation enum)."""
    flight, truth = simulate_flight(seed=seed, duration_s=300.0, mount_deg=mount_deg)
    log = simulated_log(flight)
    params = {"COMPASS_ORIENT": 0, "COMPASS_EXTERNAL": 1, **({custom: 0.0} if custom else {})}
    onboard = {"autopilot": "ardupilot", "applied": False, "undone": True, "parameter_slot": 0, "parameters": params}
    return replace(log, format="dataflash", mags={0: replace(log.mags[0], onboard=onboard)},
                   firmware=Firmware("ardupilot")), truth


@pytest.fixture
def flight_of(monkeypatch):
    """run_flight on a simulated ArduPilot log (``read_flight`` replaced), returning (FlightResult | FlightRefused,
    truth)."""
    def run(seed, mount_deg, custom=None, **kwargs):
        log, truth = _ardupilot_log(seed, mount_deg, custom)
        monkeypatch.setattr(workflow, "read_flight", lambda path, units=None: log)
        try:
            return run_flight("simulated.bin", **kwargs), truth
        except FlightRefused as err:
            return err, truth
    return run


def _level_rms_deg(fit, truth) -> float:
    """The true RMS heading error of ``fit`` over 36 level headings (what its prediction predicts)."""
    yaw = np.radians(np.arange(0.0, 360.0, 10.0))
    b = Rotation.from_euler("Z", yaw[:, None]).inv().apply(truth.field_ned_ut)
    c = fit.apply(truth.readings(b, np.zeros(yaw.size)))
    d = (np.degrees(np.arctan2(c[:, 1], c[:, 0]) - np.arctan2(b[:, 1], b[:, 0])) + 180) % 360 - 180
    return float(np.sqrt(np.mean(d ** 2)))


def _parameters_part(fit) -> float:
    return float(np.sqrt(fit.predicted_heading_error_deg ** 2 - fit.prediction_parts[ROTATION_PART] ** 2))


def _check_against_truth(fit, truth) -> None:
    """The whole prediction against the truth: within twice its parameters' part (that part is the 1-sigma of the
    written calibration's own error, which the rotation part does not hold); and the rotation part is most of it
    (seeds 0-2: 2.25 / 5.19 / 6.27 deg counted, true 2.08 / 5.25 / 6.11 deg; the parameters' part 0.4-0.6 deg)."""
    true = _level_rms_deg(fit, truth)
    params = _parameters_part(fit)
    assert true > 3 * params   # beyond 3 sigma of what the prediction used to be: it did not see the error
    assert abs(fit.predicted_heading_error_deg - true) <= 2 * params


@pytest.mark.parametrize("seed", [1, 2])
def test_a_6_deg_mount_on_enum_only_firmware_is_refused(flight_of, seed):
    refused, truth = flight_of(seed, 6.0)
    assert isinstance(refused, FlightRefused), "a 6 deg mount the firmware cannot carry was accepted"
    assert refused.reason["kind"] == "rotation_firmware_cannot_carry"
    msg = str(refused)
    assert ROTATION_PART in msg and "CUST_ROT_ENABLE" in msg and "COMPASS_CUS_ROLL" in msg
    assert "re-mount the compass" in msg and "--max-heading-error" in msg and "fly slow 360" not in msg
    fit = refused.fit
    assert fit.structure in ("iron", "offsets") and _parameters_part(fit) <= MAX_HEADING_ERROR_DEG
    assert fit.predicted_heading_error_deg > MAX_HEADING_ERROR_DEG
    _check_against_truth(fit, truth)


def test_a_6_deg_mount_within_the_limit_is_accepted_with_the_part_counted(flight_of):
    """Seed 0 leaves the least (2.08 deg RMS true, 4.0 deg at worst): under the default 2.5 deg limit, accepted, the
    calibration file's predicted error the whole figure, its parameters' part apart, and the note saying so."""
    result, truth = flight_of(0, 6.0)
    r = result.compasses[0]
    fit = r.fit
    _check_against_truth(fit, truth)
    pred = r.calibration.quality.predicted_heading_error_deg
    assert pred.level == pytest.approx(fit.predicted_heading_error_deg)
    assert pred.level_from_parameters == pytest.approx(_parameters_part(fit))
    assert any(f'its part "{ROTATION_PART}"' in n for n in r.calibration.warnings)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_small_mount_is_accepted(flight_of, seed):
    """A 0.3 deg mount: accepted. Seed 0 lies within the choice's margin (``fit.SIMPLER_WITHIN``): no part, the
    prediction the parameters'; seed 1 does not: its part is counted and the whole figure is then within twice
    the parameters' part of the truth (0.25 counted, 0.27 true; without the part 0.03 was predicted)."""
    result, truth = flight_of(seed, 0.3)
    fit = result.compasses[0].fit
    assert fit.structure == "iron"
    true = _level_rms_deg(fit, truth)
    if seed == 0:
        assert ROTATION_PART not in fit.prediction_parts
        assert flight_prediction(fit)["level_from_parameters"] == fit.predicted_heading_error_deg
        assert not any(ROTATION_PART in n for n in fit.notes)
    else:
        assert abs(fit.predicted_heading_error_deg - true) <= 2 * _parameters_part(fit)


def test_a_firmware_with_custom_angles_gets_the_rotation_and_no_part(flight_of):
    result, truth = flight_of(0, 6.0, "CUST_ROT_ENABLE")
    fit = result.compasses[0].fit
    assert fit.structure == "rotation" and ROTATION_PART not in fit.prediction_parts
    assert _level_rms_deg(fit, truth) <= 4 * fit.predicted_heading_error_deg   # 0.031 true, 0.022 predicted


def test_the_cli_exits_3_naming_the_cause_and_the_fixes(monkeypatch, tmp_path, capsys):
    log, _ = _ardupilot_log(1, 6.0, None)
    monkeypatch.setattr(workflow, "read_flight", lambda path, units=None: log)
    out = tmp_path / "c.json"
    assert main(["flight", "simulated.bin", "-o", str(out), "--report", str(tmp_path / "report")]) == 3
    err = capsys.readouterr().err
    assert ROTATION_PART in err and "re-mount the compass" in err and "CUST_ROT_ENABLE" in err
    assert not out.exists()
    page = (tmp_path / "report" / "index.html").read_text()
    assert ROTATION_PART in page and "re-mount the compass" in page
