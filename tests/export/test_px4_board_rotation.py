"""PX4 flight calibration on a board mounted at SENS_BOARD_ROT != 0: flight, then export, then the exported
parameters applied the way PX4 applies them, against the simulation's truth.

A flight fit's W maps the raw sensor_mag into the body axes of the logged attitude. PX4
(src/lib/sensor_calibration/Magnetometer.cpp ``ParametersUpdate`` / ``set_rotation``) rotates an EXTERNAL
magnetometer by CAL_MAGn_ROT alone (times the SENS_BOARD_*_OFF levelling, 0 here) and an INTERNAL one by
SENS_BOARD_ROT whatever CAL_MAGn_ROT says (reset to -1): so the external one's entry is the one nearest W (not
R_board W: an outside review found CAL_MAG0_ROT 3 exported for a YAW_45 magnetometer on a YAW_90 board, 89.6 deg of
heading error on the vehicle), and the internal one keeps only its scale and offsets, its rotation beyond R_board
being the loss. The bound: the heading error PX4's correction leaves is that of the calibration file applied to the
log's readings (the same parameters, the entry carrying the fitted rotation to the snap's 0.5 deg), and within twice
the flight's own prediction (its figure is the parameters' error; the truth is one draw of it).
"""

import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import compasscal.flight.workflow as workflow
from compasscal.export.firmware_input import ResidualRefused
from compasscal.export.writer import export_text
from compasscal.flight import simulated_log
from compasscal.flight.workflow import run_flight
from compasscal.geometry.orientations import ORIENTATIONS
from compasscal.io.log import Firmware
from compasscal.simulation.flight import simulate_flight

from test_export_px4 import load_qgc_params

BY_VALUE = {o.value: o for o in ORIENTATIONS}
UT_TO_GAUSS = 0.01


def px4_body_field(raw_gauss, p, n, board, external):
    """PX4's body-frame field from raw sensor_mag rows (gauss), Magnetometer.hpp ``Correct``:
    ``_rotation * (_scale * (data - _offset))`` (no power compensation), ``_rotation`` from Magnetometer.cpp
    ``ParametersUpdate``: R(CAL_MAGn_ROT) for an external magnetometer, R(SENS_BOARD_ROT) for an internal one
    ("internal sensors follow board rotation"), times the SENS_BOARD_*_OFF levelling (``set_rotation``; 0 here)."""
    off = np.array([p[f"CAL_MAG{n}_{a}OFF"] for a in "XYZ"])
    d = [p[f"CAL_MAG{n}_{a}SCALE"] for a in "XYZ"]
    o = [p[f"CAL_MAG{n}_{a}ODIAG"] for a in "XYZ"]
    scale = np.array([[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]])
    rotation = BY_VALUE[int(p.get(f"CAL_MAG{n}_ROT", 0)) if external else board].matrix
    return (raw_gauss - off) @ scale.T @ rotation.T


def level_heading_error_deg(correct, truth, sensor_of_body):
    """RMS heading error over a level turn (every 10 deg) of ``correct`` applied to the sensor's readings."""
    yaw = np.radians(np.arange(0.0, 360.0, 10.0))
    body = Rotation.from_euler("Z", yaw[:, None]).inv().apply(truth.field_ned_ut)
    out = correct(sensor_of_body(truth.readings(body, np.zeros(yaw.size))))
    d = (np.degrees(np.arctan2(out[:, 1], out[:, 0]) - np.arctan2(body[:, 1], body[:, 0])) + 180.0) % 360.0 - 180.0
    return float(np.sqrt(np.mean(d ** 2)))


def _flight_and_export(monkeypatch, tmp_path, mount, board, external):
    """A simulated PX4 log (the magnetometer at orientation ``mount`` + 0.5 deg, SENS_BOARD_ROT ``board``), flown and
    exported; the flight's compass result, its truth, and the exported parameters."""
    flight, truth = simulate_flight(seed=1, duration_s=300.0, mount_deg=0.5)
    log = simulated_log(flight)
    m = BY_VALUE[mount].matrix   # raw sensor = M^T body: rows body @ M
    params = {"CAL_MAG0_ROT": 0 if external else -1, "CAL_MAG0_ID": 1234}
    onboard = {"autopilot": "px4", "applied": False, "index": 0, "parameters": params, "is_external": external}
    mag = replace(log.mags[0], field=log.mags[0].field @ m, onboard=onboard)
    log = replace(log, format="ulog", mags={0: mag}, firmware=Firmware("px4"),
                  metadata={**log.metadata, "board_rotation": board})
    monkeypatch.setattr(workflow, "read_flight", lambda path, units=None: log)
    result = run_flight("simulated.ulg").compasses[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        text, _ = export_text(result.calibration, "px4")
    path = tmp_path / "mag.params"
    path.write_text(text)
    return result, truth, m, load_qgc_params(path)


@pytest.mark.parametrize("board", [2, 0])   # YAW_90 board: the reviewer's case; level board: unchanged
def test_external_magnetometer_entry_is_nearest_w_not_board_w(monkeypatch, tmp_path, board):
    result, truth, m, p = _flight_and_export(monkeypatch, tmp_path, 1, board, external=True)   # YAW_45
    assert p["CAL_MAG0_ROT"] == 1   # SENS_BOARD_ROT does not act on an external magnetometer
    fit = result.fit
    on_log = level_heading_error_deg(fit.apply, truth, lambda raw: raw @ m)
    on_vehicle = level_heading_error_deg(lambda s: px4_body_field(s * UT_TO_GAUSS, p, 0, board, True), truth,
                                         lambda raw: raw @ m)
    assert on_vehicle == pytest.approx(on_log, abs=0.05)
    assert on_vehicle <= 2.0 * fit.predicted_heading_error_deg


def test_internal_magnetometer_keeps_scale_and_offsets_and_follows_the_board(monkeypatch, tmp_path):
    """An internal magnetometer on a YAW_45 board (+ 0.5 deg): the flight's W maps its readings into the body axes
    (fitted here with the sensor logged as external, where the flight fits the rotation; then re-labelled internal,
    the W unchanged: the body axes are the same); PX4 applies SENS_BOARD_ROT, so export writes the scale and offsets
    and costs only the rotation beyond R_board (the 0.5 deg), not W's whole 45 deg. (The flight itself does not yet
    fit an internal magnetometer on a rotated board: it costs its rotation from the identity, not from R_board.)"""
    board = 1
    result, truth, m, _ = _flight_and_export(monkeypatch, tmp_path, board, board, external=True)
    cal = result.calibration
    prov = {**cal.metadata["provenance"], "is_external": False,
            "onboard_parameters": {**cal.metadata["provenance"]["onboard_parameters"], "CAL_MAG0_ROT": -1}}
    cal = replace(cal, metadata={**cal.metadata, "provenance": prov})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        text, notes = export_text(cal, "px4")
    path = tmp_path / "internal.params"
    path.write_text(text)
    p = load_qgc_params(path)
    assert "CAL_MAG0_ROT" not in p   # PX4 resets an internal one's to -1 and applies SENS_BOARD_ROT
    assert "_ROT are left as they are" in text
    on_log = level_heading_error_deg(result.fit.apply, truth, lambda raw: raw @ m)
    on_vehicle = level_heading_error_deg(lambda s: px4_body_field(s * UT_TO_GAUSS, p, 0, board, False), truth,
                                         lambda raw: raw @ m)
    assert on_vehicle <= on_log + 0.6    # at most the 0.5 deg residual mount the board rotation drops, at level
    assert on_vehicle <= 2.0 * result.fit.predicted_heading_error_deg + 0.6
    # without SENS_BOARD_ROT in the log what the internal one loses is unknown: refused, naming it, nothing written
    unknown = {k: v for k, v in prov.items() if k != "board_rotation"}
    with pytest.raises(ResidualRefused, match="SENS_BOARD_ROT"):
        export_text(replace(cal, metadata={**cal.metadata, "provenance": unknown}), "px4")
