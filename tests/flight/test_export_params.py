"""Motor compensation export, proven by applying each firmware's own correction formula to raw samples."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.calibration import Calibration
from compasscal.errors import ExportError
from compasscal.flight.export_params import ardupilot_motor_params, px4_motor_params


def _cal(units: str, signal: str, rng) -> tuple[Calibration, np.ndarray]:
    S = np.eye(3) + 0.04 * rng.standard_normal((3, 3))
    W = 0.5 * (S + S.T)                       # symmetric: expressible as DIA/ODI and as PX4 scales
    o = rng.uniform(-300, 300, 3)
    c = rng.uniform(-3, 3, 3)                 # units per A (or per unit throttle)
    cal = Calibration(offset=o, matrix=W, field_strength=500.0, units=units, model="flight-iron",
                      interference={"signal": signal, "coefficients": c.tolist(), "units": f"{units} per A"})
    return cal, c


def _samples(signal: str, field_scale: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """200 raw readings and their current (0-40 A) or throttle (0-1)."""
    raw = rng.uniform(-field_scale, field_scale, (200, 3))
    return raw, rng.uniform(0, 40 if signal == "current" else 1, 200)


@pytest.mark.parametrize("signal", ["current", "throttle"])
def test_ardupilot_correct_field_reproduces_the_calibration(signal, rng):
    cal, _ = _cal("mgauss", signal, rng)
    params = dict(ardupilot_motor_params(cal, instance=2))
    assert params["COMPASS_MOTCT"] == (2.0 if signal == "current" else 1.0)
    mot = np.array([params[f"COMPASS_MOT2_{a}"] for a in "XYZ"])
    raw, s = _samples(signal, 600.0, rng)
    # AP_Compass_Backend::correct_field: mag += offsets; mag = mat * mag; mag += mot * (current | throttle)
    ofs = -cal.offset
    mat = cal.matrix
    firmware = (raw + ofs) @ mat.T + s[:, None] * mot
    assert np.allclose(firmware, cal.apply(raw, s), atol=1e-9)


@pytest.mark.parametrize("signal", ["current", "throttle"])
def test_px4_correct_reproduces_the_calibration(signal, rng):
    cal, _ = _cal("gauss", signal, rng)
    params = dict(px4_motor_params(cal, index=1))
    assert params["CAL_MAG_COMP_TYP"] == (2.0 if signal == "current" else 1.0)
    comp = np.array([params[f"CAL_MAG1_{a}COMP"] for a in "XYZ"])
    raw, s = _samples(signal, 0.6, rng)
    # Magnetometer::Correct: R * (S * ((data + power * comp) - offset)); power = current_a * 0.001 or throttle
    power = s * 0.001 if signal == "current" else s
    firmware = ((raw + power[:, None] * comp) - cal.offset) @ cal.matrix.T
    assert np.allclose(firmware, cal.apply(raw, s), atol=1e-12)


def test_units_converted_and_no_term_disables(rng):
    cal, c = _cal("uT", "current", rng)
    params = dict(ardupilot_motor_params(cal))
    assert np.allclose([params[f"COMPASS_MOT_{a}"] for a in "XYZ"], -(cal.matrix @ c) * 10.0)   # uT -> mGauss
    plain = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="full")
    assert dict(ardupilot_motor_params(plain)) == {"COMPASS_MOTCT": 0.0, "COMPASS_MOT_X": 0.0,
                                                   "COMPASS_MOT_Y": 0.0, "COMPASS_MOT_Z": 0.0}
    assert dict(px4_motor_params(plain))["CAL_MAG_COMP_TYP"] == 0.0
    with pytest.raises(ExportError):
        ardupilot_motor_params(cal, instance=4)


def test_residual_calibration_not_exported(rng):
    cal, _ = _cal("gauss", "current", rng)
    residual = Calibration(offset=cal.offset, matrix=cal.matrix, field_strength=0.5, units="gauss",
                           model="flight-iron", interference=cal.interference,
                           metadata={"flight": {"residual_mode": True}})
    with pytest.raises(ExportError, match="residual"):
        px4_motor_params(residual)
