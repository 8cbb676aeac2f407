"""`flight` on a PX4 log of an INTERNAL magnetometer on a board mounted at SENS_BOARD_ROT != 0. PX4 rotates an
internal magnetometer by SENS_BOARD_ROT whatever CAL_MAGn_ROT says (src/lib/sensor_calibration/Magnetometer.cpp
``ParametersUpdate``), so the flight's models are fitted in the board's axes (``orientation.FirmwareFrame``,
``core.firmware.dropped_frame``): the iron model there is what PX4 applies, and the rotation left to cost is only
the one beyond R_board. Before, they were fitted and costed from the identity: the simulated YAW_45 board (seed 1,
0.5 deg residual mount) was refused at 49.1 deg predicted, 46.1 of it "the mounting rotation the firmware cannot
carry".

Known truth: the same simulated flight on a level board (SENS_BOARD_ROT 0), which the flight already fits in the
log's own axes: on a rotated board it gives the same fit turned by the board (W_board = W_level M, o_board = M^T
o_level) and the same prediction; the exported parameters, applied as PX4 applies them (R_board S (m - o)), give
the calibration file's heading, and on the reviewer's case (seed 1) the prediction is within the noise-derived
band of the truth (twice the parameters' part, as in test_enum_snap). Seeds 0-3 at 0.5 deg residual, predicted /
true level deg on the vehicle: 0.057/0.161, 0.420/0.440, 0.483/0.512, 0.124/0.340, the same as on a level board
(the residual rotation is counted only where the rotation model beats iron by the choice's margin:
``rotation_left``, unchanged)."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import compasscal.flight.workflow as workflow
from compasscal.export.writer import export_text
from compasscal.flight import simulated_log
from compasscal.flight.workflow import ROTATION_PART, flight_prediction, run_flight
from compasscal.geometry.orientations import ORIENTATIONS
from compasscal.io.log import Firmware
from compasscal.simulation.flight import simulate_flight

BY_VALUE = {o.value: o for o in ORIENTATIONS}
UT_TO_GAUSS = 0.01


def _run(monkeypatch, seed: int, board: int):
    """(compass result, truth, M): the simulated flight (0.5 deg residual mount) as a PX4 log of an internal
    magnetometer (CAL_MAG0_ROT -1) on a board at SENS_BOARD_ROT ``board`` (readings in the board's axes:
    v_sensor = M^T v), flown with the defaults."""
    flight, truth = simulate_flight(seed=seed, duration_s=300.0, mount_deg=0.5)
    log = simulated_log(flight)
    M = BY_VALUE[board].matrix
    onboard = {"autopilot": "px4", "applied": False, "index": 0, "is_external": False,
               "parameters": {"CAL_MAG0_ROT": -1, "CAL_MAG0_ID": 1234}}
    mag = replace(log.mags[0], field=log.mags[0].field @ M, onboard=onboard)
    log = replace(log, format="ulog", mags={0: mag}, firmware=Firmware("px4"),
                  metadata={**log.metadata, "board_rotation": board})
    monkeypatch.setattr(workflow, "read_flight", lambda path, units=None: log)
    return run_flight("simulated.ulg").compasses[0], truth, M


def _px4_params(text: str) -> dict[str, float]:
    """The QGC parameter file's names and values ('vehicle<TAB>component<TAB>name<TAB>value<TAB>type')."""
    rows = [line.split("\t") for line in text.splitlines() if line.strip() and not line.startswith("#")]
    return {name: float(value) for _, _, name, value, _ in rows}


def _level_rms_deg(correct, truth, M) -> float:
    """RMS heading error over 36 level headings of ``correct`` applied to the noise-free readings (uT)."""
    yaw = np.radians(np.arange(0.0, 360.0, 10.0))
    body = Rotation.from_euler("Z", yaw[:, None]).inv().apply(truth.field_ned_ut)
    out = correct(truth.readings(body, np.zeros(yaw.size)) @ M)
    d = (np.degrees(np.arctan2(out[:, 1], out[:, 0]) - np.arctan2(body[:, 1], body[:, 0])) + 180) % 360 - 180
    return float(np.sqrt(np.mean(d ** 2)))


@pytest.mark.parametrize("board", [1, 9])   # YAW_45, ROLL_180_YAW_45: no right angle finds them
def test_an_internal_magnetometer_on_a_rotated_board_is_fitted_in_the_boards_axes(monkeypatch, board):
    level, _, _ = _run(monkeypatch, 1, 0)
    r, truth, M = _run(monkeypatch, 1, board)
    fit = r.fit
    assert fit.orientation["frame"] == f"SENS_BOARD_ROT {board}" and fit.structure == level.fit.structure
    np.testing.assert_allclose(fit.orientation["R0"], M, atol=1e-12)
    scale = np.max(np.abs(level.fit.W))
    np.testing.assert_allclose(fit.W, level.fit.W @ M, rtol=0, atol=1e-6 * scale)
    np.testing.assert_allclose(fit.offset, M.T @ level.fit.offset, rtol=0, atol=1e-6 * np.max(np.abs(fit.offset)))
    assert fit.predicted_heading_error_deg == pytest.approx(level.fit.predicted_heading_error_deg, rel=1e-4)
    assert fit.prediction_parts.get(ROTATION_PART, 0.0) < 1.0   # the 0.5 deg residual at most, not the board's 45
    # the exported parameters as PX4 applies them to an internal magnetometer: R(SENS_BOARD_ROT) S (m - o)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        text, _ = export_text(r.calibration, "px4")
    p = _px4_params(text)
    assert "CAL_MAG0_ROT" not in p   # PX4 keeps an internal one's at -1
    off = np.array([p[f"CAL_MAG0_{a}OFF"] for a in "XYZ"])
    d, o = ([p[f"CAL_MAG0_{a}{k}"] for a in "XYZ"] for k in ("SCALE", "ODIAG"))
    S = np.array([[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]])
    on_vehicle = _level_rms_deg(lambda raw: (raw * UT_TO_GAUSS - off) @ S.T @ M.T, truth, M)
    on_file = _level_rms_deg(lambda raw: fit.apply(raw, np.zeros(raw.shape[0])), truth, M)
    assert on_vehicle == pytest.approx(on_file, abs=0.01)   # float32 parameters
    params = flight_prediction(fit)["level_from_parameters"]
    assert abs(fit.predicted_heading_error_deg - on_vehicle) <= 2 * params   # 0.420 against 0.440
