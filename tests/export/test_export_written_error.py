"""--max-heading-error judges what the firmware applies: the calibration's own predicted error with the error of the
rotation the file drops (the nearest orientation entry written), not the drop alone (refc finding, stop 39: BROAD 03
exported COMPASS_ORIENT 8 with a 1.48 deg prediction and a 2.89 deg drop, 3.25 deg together, past the 3 deg limit).

The drop's heading error is computed here by brute force from the firmware's rotation (field E R^T c at level, every
0.1 deg of yaw); the figure judged is sqrt(stated^2 + worst drop^2), the stated figure without its lag part (as
calibrate judges it)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.export import ExportOptions, RotationLossError, export_calibration
from _support.export_helpers import make_cal

ROLL_180 = np.diag([1.0, -1.0, -1.0])   # ArduPilot/PX4 entry 8
DIP_DEG = 68.0
OFF_DEG = 1.0   # about x, off the entry: its heading cost at 68 deg dip is ~tan(dip) x 1 deg, under the 3 deg limit


def _r_true() -> np.ndarray:
    return ROLL_180 @ Rotation.from_euler("x", OFF_DEG, degrees=True).as_matrix()


def _drop_deg() -> tuple[float, float]:
    """Worst and RMS over yaw of the heading change the written entry E makes at level: field E R^T c."""
    psi = np.radians(np.arange(0.0, 360.0, 0.1))
    dip = math.radians(DIP_DEG)
    c = np.stack([math.cos(dip) * np.cos(psi), -math.cos(dip) * np.sin(psi), np.full_like(psi, math.sin(dip))], 1)
    v = c @ (ROLL_180 @ _r_true().T).T
    d = np.degrees(np.angle(np.exp(1j * (np.arctan2(-v[:, 1], v[:, 0]) - np.arctan2(-c[:, 1], c[:, 0])))))
    return float(np.max(np.abs(d))), float(np.sqrt(np.mean(d ** 2)))


def _cal(level: float | None, from_lag: float | None = None):
    pred = None if level is None else {"level": level, "tilt30": level, "dip_deg": DIP_DEG, "from_lag": from_lag}
    quality = {"dip_deg": DIP_DEG} if pred is None else {"dip_deg": DIP_DEG, "predicted_heading_error_deg": pred}
    return make_cal(matrix=_r_true(), frame="accelerometer", quality=quality)


def _figure(text: str) -> float:
    return float(text.split("predicted heading error as written ")[1].split(" deg")[0])


def test_the_drop_and_the_prediction_are_judged_together(tmp_path):
    worst, rms = _drop_deg()
    assert 2.0 < worst < 3.0                       # the drop alone is within the limit ...
    stated = 2.0
    assert math.hypot(stated, worst) > 3.0          # ... the two together are not
    with pytest.raises(RotationLossError) as err:
        export_calibration(_cal(stated), "ardupilot", tmp_path / "no.param")
    text = str(err.value)
    assert err.value.exit_code == 3 and not (tmp_path / "no.param").exists()
    assert _figure(text) == pytest.approx(math.hypot(stated, worst), abs=0.01)
    assert f"RMS over yaw {rms:.2f} deg" in text
    # the fixes: the exact rotation, or a higher limit, or the loss accepted
    assert "(--rotation custom)" in text and "raise --max-heading-error" in text and "--allow-rotation-loss" in text
    # accepted at a higher limit: the combined figure is in the file's header
    export_calibration(_cal(stated), "ardupilot", tmp_path / "yes.param", options=ExportOptions(
        max_heading_error_deg=3.5))
    header = [ln for ln in (tmp_path / "yes.param").read_text().splitlines() if "as written" in ln]
    assert len(header) == 1 and _figure(header[0]) == pytest.approx(math.hypot(stated, worst), abs=0.01)
    assert "within --max-heading-error" in header[0]


def test_the_lag_part_is_left_out_as_calibrate_leaves_it_out(tmp_path):
    worst, _ = _drop_deg()
    level, lag = 2.0, 1.8   # judged: sqrt(2.0^2 - 1.8^2) = 0.87 deg
    notes = export_calibration(_cal(level, lag), "ardupilot", tmp_path / "lag.param")
    (note,) = [n for n in notes if "as written" in n]
    assert _figure(note) == pytest.approx(math.hypot(math.sqrt(level ** 2 - lag ** 2), worst), abs=0.01)
    assert f"without its lag's {lag:.2f} deg, not judged" in note


def test_without_a_prediction_the_drop_alone_is_judged(tmp_path):
    worst, _ = _drop_deg()
    notes = export_calibration(_cal(None), "ardupilot", tmp_path / "none.param")
    (note,) = [n for n in notes if "states no predicted heading error" in n]
    assert f"up to {worst:.2f} deg" in note
