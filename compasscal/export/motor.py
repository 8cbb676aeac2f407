"""Motor / power compensation parameters for a calibration with an ``interference`` term.

compasscal's model: ``calibrated = W (raw - o - c s)`` = ``W (raw - o) - (W c) s``, ``c`` in the calibration's
units per A (or per unit throttle) in the raw frame.

ArduPilot (libraries/AP_Compass/AP_Compass_Backend.cpp ``correct_field``, 4.x)::

    mag += offsets; mag *= scale_factor; mag = mat * mag;          // the iron correction, body axes
    state.motor_offset = mot * _compass._thr;                      // COMPASS_MOTCT 1 (throttle 0-1), or
    state.motor_offset = mot * current;                            // COMPASS_MOTCT 2 (battery current, A)
    mag += state.motor_offset;                                     // added AFTER the matrix

so with the firmware's whole linear map on the raw reading ``L = mat E`` (E = COMPASS_ORIENTn's rotation, applied
before ``correct_field``) ``COMPASS_MOT{,2,3}_{X,Y,Z} = -L c`` in mGauss per A (per unit throttle), in the corrected
body frame; one ``COMPASS_MOTCT`` serves every compass.

PX4 (src/lib/sensor_calibration/Magnetometer.hpp ``Correct``; src/modules/sensors/vehicle_magnetometer/
VehicleMagnetometer.cpp sets the power)::

    return _rotation * (_scale * ((data + _power * _power_compensation) - _offset));
    float power = bat_stat.current_a * 0.001f; // current in [kA]        (CAL_MAG_COMP_TYP 2 / 3: battery 0 / 1)
    cal.UpdatePower(controls.control[actuator_controls_s::INDEX_THROTTLE]);  (CAL_MAG_COMP_TYP 1: throttle)

so ``CAL_MAGn_{X,Y,Z}COMP = -c`` in gauss per kA (current: -1000 c per A) or gauss per unit throttle, in the
sensor (raw) frame, *before* the scale and rotation. CAL_MAG_COMP_TYP is an INT32 parameter
(sensor_params_mag.c ``PARAM_DEFINE_INT32(CAL_MAG_COMP_TYP, 0)``).
"""

from __future__ import annotations

import numpy as np

from ..data.calibration import Calibration
from ..core.errors import ExportError
from .form import AutopilotForm

ARDUPILOT_MOTCT = {"throttle": 1, "current": 2}
PX4_COMP_TYP = {"throttle": 1, "current": 2}       # 2: battery 0 current (3: battery 1)


def interference_signal(cal: Calibration) -> str | None:
    """"current", "throttle" or None (no interference term)."""
    return None if cal.interference is None else str(cal.interference["signal"])


def _coefficients(form: AutopilotForm) -> tuple[str | None, np.ndarray]:
    """The interference coefficients c of the firmware's raw input, in the form's unit per A / per unit throttle."""
    cal = form.source
    if cal.interference is None:
        return None, np.zeros(3)
    if (cal.metadata.get("flight") or {}).get("residual_mode"):
        raise ExportError("the calibration is a residual correction of an onboard-calibrated field: its "
                          "interference term is in the calibrated frame, not the sensor's; fit a log with the raw "
                          "field (ArduPilot MAG, PX4 sensor_mag at >= 5 Hz) to export motor compensation")
    c = np.asarray(cal.interference["coefficients"], dtype=np.float64) * form.unit_factor
    return str(cal.interference["signal"]), c


def ardupilot_motor_params(form: AutopilotForm, *, instance: int = 1) -> dict[str, float]:
    """COMPASS_MOTCT and COMPASS_MOT{,2,3}_X/Y/Z for compass ``instance`` (1-3) of an ArduPilot form (mGauss, body
    axes); empty without an interference term (a vehicle's own compensation is never reset)."""
    if instance not in (1, 2, 3):
        raise ExportError(f"ArduPilot has compasses 1-3, not {instance}")
    signal, c = _coefficients(form)
    if signal is None:
        return {}
    sfx = "" if instance == 1 else str(instance)
    mot = -(form.matrix @ form.rotation.matrix @ c)     # L = mat E, the firmware's map of the raw reading
    out: dict[str, float] = {"COMPASS_MOTCT": ARDUPILOT_MOTCT[signal]}
    out.update({f"COMPASS_MOT{sfx}_{axis}": float(v) for axis, v in zip("XYZ", mot)})
    return out


def px4_motor_params(form: AutopilotForm, *, index: int = 0) -> dict[str, float]:
    """CAL_MAG_COMP_TYP (int) and CAL_MAG{index}_X/Y/ZCOMP (index 0-3) of a PX4 form (gauss, sensor axes); empty
    without an interference term."""
    if index not in (0, 1, 2, 3):
        raise ExportError(f"PX4 has magnetometer calibration slots 0-3, not {index}")
    signal, c = _coefficients(form)
    if signal is None:
        return {}
    comp = -c * (1000.0 if signal == "current" else 1.0)     # gauss per kA: PX4 feeds current_a * 0.001
    out: dict[str, float] = {"CAL_MAG_COMP_TYP": PX4_COMP_TYP[signal]}
    out.update({f"CAL_MAG{index}_{axis}COMP": float(v) for axis, v in zip("XYZ", comp)})
    return out
