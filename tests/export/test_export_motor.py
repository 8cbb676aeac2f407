"""Motor compensation export, proven by applying each firmware's own correction formula to the written file."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.core.errors import ExportError
from compasscal.export import ExportOptions, export_calibration
from _support.export_helpers import rel_diff, rotation
from test_export_ardupilot import ardupilot_correct_field, load_param_file
from test_export_px4 import load_qgc_params, px4_correct


def _cal(units: str, signal: str, rng, matrix=None, frame="sensor") -> Calibration:
    S = np.eye(3) + 0.04 * rng.standard_normal((3, 3))
    W = 0.5 * (S + S.T) if matrix is None else matrix   # symmetric: expressible as DIA/ODI and as PX4 scales
    scale = {"mgauss": 1.0, "gauss": 1e-3, "uT": 0.1}[units]
    c = rng.uniform(-3, 3, 3) * scale                    # units per A (or per unit throttle)
    return Calibration(offset=rng.uniform(-300, 300, 3) * scale, matrix=W, field_strength=500.0 * scale,
                       units=units, model="flight-iron", frame=frame,
                       interference={"signal": signal, "coefficients": c.tolist(), "units": f"{units} per A"})


def _samples(cal: Calibration, signal: str, rng) -> tuple[np.ndarray, np.ndarray]:
    """200 raw readings and their current (0-40 A) or throttle (0-1)."""
    raw = cal.offset + rng.uniform(-1, 1, (200, 3)) * cal.field_strength
    return raw, rng.uniform(0, 40 if signal == "current" else 1, 200)


@pytest.mark.parametrize("signal", ["current", "throttle"])
@pytest.mark.parametrize("instance", [1, 2])
def test_ardupilot_correct_field_reproduces_the_calibration(tmp_path, signal, instance, rng):
    cal = _cal("mgauss", signal, rng)
    export_calibration(cal, "ardupilot", tmp_path / "m.param", instance=instance)
    p = load_param_file(tmp_path / "m.param")
    sfx = "" if instance == 1 else str(instance)
    assert p["COMPASS_MOTCT"] == (2.0 if signal == "current" else 1.0)
    assert not any(k.startswith("COMPASS_MOT_") for k in p) or instance == 1   # only the compass's own slot
    mot = np.array([p[f"COMPASS_MOT{sfx}_{a}"] for a in "XYZ"])
    raw, s = _samples(cal, signal, rng)
    # AP_Compass_Backend::correct_field: mag += offsets; mag = mat * mag; mag += mot * (current | throttle)
    firmware = ardupilot_correct_field(raw, p, sfx) + s[:, None] * mot
    assert rel_diff(firmware, cal.apply(raw, s)) <= 1e-6


def test_ardupilot_motor_offsets_follow_the_orientation(tmp_path, rng):
    """With a mounting rotation written as COMPASS_ORIENT (custom), MOT is in the body frame after it."""
    r = rotation([0.3, 1.0, 0.2], 40.0)
    cal = _cal("mgauss", "current", rng, matrix=r @ np.diag([1.02, 0.98, 1.0]), frame="accelerometer")
    export_calibration(cal, "ardupilot", tmp_path / "r.param", options=ExportOptions(rotation="custom"))
    p = load_param_file(tmp_path / "r.param")
    from test_export_mounting import from_euler_f32
    e = from_euler_f32(p["CUST_ROT1_ROLL"], p["CUST_ROT1_PITCH"], p["CUST_ROT1_YAW"])
    raw, s = _samples(cal, "current", rng)
    mot = np.array([p[f"COMPASS_MOT_{a}"] for a in "XYZ"])
    firmware = ardupilot_correct_field(raw @ e.T, p) + s[:, None] * mot   # rotate_field, then correct_field
    assert rel_diff(firmware, cal.apply(raw, s)) <= 2e-6


@pytest.mark.parametrize("signal", ["current", "throttle"])
def test_px4_correct_reproduces_the_calibration(tmp_path, signal, rng):
    cal = _cal("gauss", signal, rng)
    export_calibration(cal, "px4", tmp_path / "m.params", instance=1)
    p = load_qgc_params(tmp_path / "m.params")
    assert p["CAL_MAG_COMP_TYP"] == (2 if signal == "current" else 1) and isinstance(p["CAL_MAG_COMP_TYP"], int)
    comp = np.array([p[f"CAL_MAG1_{a}COMP"] for a in "XYZ"])
    raw, s = _samples(cal, signal, rng)
    # Magnetometer::Correct: R * (S * ((data + power * comp) - offset)); power = current_a * 0.001 or throttle
    power = s * 0.001 if signal == "current" else s
    firmware = px4_correct(raw + power[:, None] * comp, p, 1)
    assert rel_diff(firmware, cal.apply(raw, s)) <= 1e-6


def test_units_converted_and_no_term_writes_nothing(tmp_path, rng):
    cal = _cal("uT", "current", rng)
    export_calibration(cal, "ardupilot", tmp_path / "u.param")
    p = load_param_file(tmp_path / "u.param")
    raw, s = _samples(cal, "current", rng)
    mot = np.array([p[f"COMPASS_MOT_{a}"] for a in "XYZ"])
    assert rel_diff(ardupilot_correct_field(raw * 10, p) + s[:, None] * mot, cal.apply(raw, s) * 10) <= 1e-6
    plain = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="full")
    export_calibration(plain, "px4", tmp_path / "n.params")
    assert not any("COMP" in k for k in load_qgc_params(tmp_path / "n.params"))


def test_residual_calibration_not_exported(tmp_path, rng):
    cal = _cal("gauss", "current", rng)
    residual = Calibration(offset=cal.offset, matrix=cal.matrix, field_strength=0.5, units="gauss",
                           model="flight-iron", interference=cal.interference,
                           metadata={"flight": {"residual_mode": True}})
    with pytest.raises(ExportError, match="residual"):
        export_calibration(residual, "px4", tmp_path / "r.params")
