"""`flight` and `export --format px4` on a PX4 log whose board has levelling offsets SENS_BOARD_X/Y/Z_OFF.

PX4 applies them to every magnetometer, internal and external alike, on the left of its rotation
(src/lib/sensor_calibration/Magnetometer.cpp ``set_rotation``: ``_rotation = Dcmf(GetSensorLevelAdjustment()) *
get_rot_matrix(rotation)``, "always apply board level adjustments"; Utilities.cpp ``GetSensorLevelAdjustment``:
``Eulerf{radians(X_OFF), radians(Y_OFF), radians(Z_OFF)}``, i.e. roll, pitch, yaw, ``Rz Ry Rx``), and to the IMU
alike (so the logged attitude's body axes include them). Before, compasscal took R_level as the identity: the
simulated internal magnetometer at SENS_BOARD_ROT 1 with offsets (1.5, -1.0, 2.0) deg was fitted in R_board's
axes: seed 0 exported at 2.26 deg true level error on the vehicle (2.36 predicted), seeds 1-3 refused (a 47 deg
"mounting rotation the firmware cannot carry"); the external one at CAL_MAG0_ROT 2 the same (2.26 true; seeds 1-3
refused at 92 deg). After, predicted / true on the vehicle, seeds 0-3: internal 0.057/0.161, 0.420/0.440,
0.483/0.512, 0.124/0.340 (the level board's figures exactly); external 0.207/0.161, 0.420/0.440, 0.483/0.512,
0.311/0.340.

Known truth: the same simulated flight, its readings turned into the sensor's axes by ``(R_level R_board)^T`` (an
internal magnetometer) or ``(R_level R_mount)^T`` (an external one, CAL_MAG0_ROT as the mount): the exported
parameters applied as PX4 applies them (``R_level R S (m - o)``) give the heading the calibration file predicts,
the prediction within the noise-derived band of the truth (twice the parameters' part, as test_px4_internal_board),
and the fit is the level board's turned by the whole rotation.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import compasscal.flight.workflow as workflow
from compasscal.core.errors import CalibrationFileError
from compasscal.core.firmware import px4_level_matrix
from compasscal.data.provenance import read_provenance
from compasscal.export.writer import export_text
from compasscal.flight import read_flight, simulated_log
from compasscal.flight.inputs import flight_provenance
from compasscal.flight.workflow import flight_prediction, run_flight
from compasscal.geometry.orientations import ORIENTATIONS, orientation_matrix
from compasscal.io.log import Firmware
from compasscal.simulation.flight import simulate_flight
from flight_helpers import real_log
from test_px4_internal_board import _level_rms_deg, _px4_params

BY_VALUE = {o.value: o for o in ORIENTATIONS}
UT_TO_GAUSS = 0.01
LEVEL_DEG = (1.5, -1.0, 2.0)   # SENS_BOARD_X_OFF (roll), Y_OFF (pitch), Z_OFF (yaw)


def _run(monkeypatch, seed: int, board: int, level_deg, external_rot: int | None = None):
    """(compass result, truth, A): the simulated flight (0.5 deg residual mount) as a PX4 log on a board at
    SENS_BOARD_ROT ``board`` levelled by ``level_deg``, of an internal magnetometer (``external_rot`` None:
    CAL_MAG0_ROT -1, PX4 applies R_level R_board) or an external one mounted at CAL_MAG0_ROT ``external_rot``
    (PX4 applies R_level R(ROT)); readings in the sensor's axes: v_sensor = A^T v, A the rotation PX4 applies."""
    flight, truth = simulate_flight(seed=seed, duration_s=300.0, mount_deg=0.5)
    log = simulated_log(flight)
    level = orientation_matrix(*level_deg)
    A = level @ BY_VALUE[board if external_rot is None else external_rot].matrix
    rot = -1 if external_rot is None else external_rot
    onboard = {"autopilot": "px4", "applied": False, "index": 0, "is_external": external_rot is not None,
               "parameters": {"CAL_MAG0_ROT": rot, "CAL_MAG0_ID": 1234}}
    mag = replace(log.mags[0], field=log.mags[0].field @ A, onboard=onboard)
    log = replace(log, format="ulog", mags={0: mag}, firmware=Firmware("px4"),
                  metadata={**log.metadata, "board_rotation": board, "board_level_deg": list(level_deg)})
    monkeypatch.setattr(workflow, "read_flight", lambda path, units=None: log)
    return run_flight("simulated.ulg").compasses[0], truth, A


def _on_vehicle(r, truth, A, level_deg, board: int) -> tuple[float, float, dict[str, float]]:
    """(true level RMS heading error of the exported parameters as PX4 applies them, of the calibration file, the
    parameters): PX4's ``R_level R S (m - o)``, R = R(CAL_MAG0_ROT) where written (external), else R(SENS_BOARD_ROT)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        text, _ = export_text(r.calibration, "px4")
    p = _px4_params(text)
    off = np.array([p[f"CAL_MAG0_{a}OFF"] for a in "XYZ"])
    d, o = ([p[f"CAL_MAG0_{a}{k}"] for a in "XYZ"] for k in ("SCALE", "ODIAG"))
    S = np.array([[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]])
    rot = int(p.get("CAL_MAG0_ROT", board))
    applied = orientation_matrix(*level_deg) @ BY_VALUE[rot].matrix
    vehicle = _level_rms_deg(lambda raw: (raw * UT_TO_GAUSS - off) @ S.T @ applied.T, truth, A)
    on_file = _level_rms_deg(lambda raw: r.fit.apply(raw, np.zeros(raw.shape[0])), truth, A)
    return vehicle, on_file, p


def test_the_level_matrix_is_pxs_euler_roll_pitch_yaw():
    # Dcmf(Eulerf(roll, pitch, yaw)) = Rz(yaw) Ry(pitch) Rx(roll), roll = X_OFF
    expected = Rotation.from_euler("ZYX", LEVEL_DEG[::-1], degrees=True).as_matrix()
    np.testing.assert_allclose(px4_level_matrix({"board_level_deg": list(LEVEL_DEG)}), expected, atol=1e-12)
    np.testing.assert_array_equal(px4_level_matrix({}), np.eye(3))   # not logged: PX4's default 0


@pytest.mark.parametrize("board", [1, 0])
def test_an_internal_magnetometer_on_a_levelled_board(monkeypatch, board):
    level, _, _ = _run(monkeypatch, 1, 0, (0.0, 0.0, 0.0))
    r, truth, A = _run(monkeypatch, 1, board, LEVEL_DEG)
    fit = r.fit
    assert "SENS_BOARD_X/Y/Z_OFF" in fit.orientation["frame"]
    np.testing.assert_allclose(fit.orientation["R0"], A, atol=1e-12)   # fitted in the axes PX4 applies
    scale = np.max(np.abs(level.fit.W))
    np.testing.assert_allclose(fit.W, level.fit.W @ A, rtol=0, atol=1e-6 * scale)
    assert fit.predicted_heading_error_deg == pytest.approx(level.fit.predicted_heading_error_deg, rel=1e-4)
    vehicle, on_file, p = _on_vehicle(r, truth, A, LEVEL_DEG, board)
    assert "CAL_MAG0_ROT" not in p
    assert vehicle == pytest.approx(on_file, abs=0.01)   # float32 parameters
    params = flight_prediction(fit)["level_from_parameters"]
    assert abs(fit.predicted_heading_error_deg - vehicle) <= 2 * params


def test_an_external_magnetometer_on_a_levelled_board(monkeypatch):
    # CAL_MAG0_ROT 2 (YAW_90): PX4 applies R_level R(2); the fitted rotation is carried as R_level^T W
    r, truth, A = _run(monkeypatch, 1, 0, LEVEL_DEG, external_rot=2)
    vehicle, on_file, p = _on_vehicle(r, truth, A, LEVEL_DEG, 0)
    assert vehicle == pytest.approx(on_file, abs=0.05)   # the entry written drops the 0.5 deg residual at most
    assert int(p.get("CAL_MAG0_ROT", -1)) in (2, 100)
    params = flight_prediction(r.fit)["level_from_parameters"]
    assert abs(r.fit.predicted_heading_error_deg - vehicle) <= 2 * params + 0.1


def test_the_ulog_reader_keeps_the_logged_levelling_in_the_provenance():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = read_flight(real_log("px4_sample.ulg"))   # SENS_BOARD_X_OFF -1.5048, Y_OFF 1.1871, Z_OFF 0
    prov = flight_provenance(log, 0)
    np.testing.assert_allclose(prov["board_level_deg"], [-1.5048006, 1.1870636, 0.0], atol=1e-6)
    assert read_provenance({"provenance": prov}) is prov
    with pytest.raises(CalibrationFileError, match="board_level_deg must be the three numbers"):
        read_provenance({"provenance": {**prov, "board_level_deg": [1.0, "x"]}})
