"""A written motor compensation carries its evidence in the file: each coefficient with its 1-sigma and how many
sigma it is, and the held-back residual with and without the term (refc finding, stop 39: a weak current term set
COMPASS_MOTCT 2 with k = (-0.53+-0.78, 2.11+-1.00, 0.31+-0.64) mGauss/A, held-back 27.4 -> 27.1 mGauss, unstated)."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.export import export_calibration

K_UT = np.array([-0.053, 0.211, 0.031])     # uT per A
STD_UT = np.array([0.078, 0.100, 0.064])


def _cal() -> Calibration:
    models = [{"model": "iron", "determined": True, "heldout_residual_mgauss": 27.4},
              {"model": "iron + interference", "determined": True, "heldout_residual_mgauss": 27.1}]
    return Calibration(offset=np.array([12.0, -30.0, 5.0]), matrix=np.eye(3), field_strength=50.0, units="uT",
                       model="flight-iron", frame="sensor",
                       interference={"signal": "current", "coefficients": K_UT.tolist(), "units": "uT per A"},
                       quality={"interference_std": STD_UT.tolist(), "models": models})


def _evidence(path) -> str:
    (line,) = [ln for ln in path.read_text().splitlines() if ln.startswith("# the interference term written")]
    return line


@pytest.mark.parametrize("fmt, names, per_unit", [
    ("ardupilot", [f"COMPASS_MOT_{a}" for a in "XYZ"], 10.0),          # mGauss per A: 10 per uT
    ("px4", [f"CAL_MAG0_{a}COMP" for a in "XYZ"], 0.01 * 1000.0)])    # gauss per kA: 0.01 per uT, x1000 per kA
def test_each_coefficient_with_its_sigma_and_the_heldout_gain(tmp_path, fmt, names, per_unit):
    path = tmp_path / f"c.{fmt}"
    export_calibration(_cal(), fmt, path)
    line = _evidence(path)
    # identity matrix and rotation: written = -k, its sigma the fit's, in the file's unit
    for name, k, s in zip(names, K_UT, STD_UT):
        assert f"{name} {-k * per_unit:.3g} +- {s * per_unit:.2g} ({abs(k) / s:.1f} sigma)" in line
    assert "held-back residual 27.1 mGauss with the term, 27.4 without (1.1 % lower)" in line


def test_the_sigmas_follow_the_coefficients_into_the_axes_the_file_writes():
    """Where the export re-expresses the fit in the firmware's raw axes (a log's COMPASS_ORIENT 2, yaw 90: x and y
    exchange), each sigma goes with its coefficient (final read, stop 39: X was printed +- 0.78 at 2.7 sigma where
    its sigma is 3.0, 0.7 sigma: a weak term shown as strong)."""
    from compasscal.export.firmware_input import composed
    from compasscal.export.motor_evidence import term_evidence
    std = np.array([0.078, 0.300, 0.064])
    cal = _cal()
    cal = Calibration(offset=cal.offset, matrix=cal.matrix, field_strength=cal.field_strength, units="uT",
                      model=cal.model, frame="sensor", interference=cal.interference,
                      quality={"interference_std": std.tolist(), "models": cal.quality.models})
    yaw90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    out = composed(cal, np.eye(3), yaw90, "test")
    np.testing.assert_allclose(out.interference["coefficients"], yaw90.T @ K_UT)
    np.testing.assert_allclose(out.quality.interference_std, np.abs(yaw90.T) @ std)
    line = term_evidence(out, np.eye(3), ["X", "Y", "Z"], "uT per A")
    k_x, s_x = (yaw90.T @ K_UT)[0], (np.abs(yaw90.T) @ std)[0]
    assert f"X {k_x:.3g} +- {s_x:.2g} ({abs(k_x) / s_x:.1f} sigma)" in line and s_x == pytest.approx(0.300)
