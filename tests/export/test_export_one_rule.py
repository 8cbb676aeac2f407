"""Export's heading limit as one rule (exprule): --max-heading-error judges what the firmware applies, the
calibration's own stated error with what the file drops (in quadrature), whether or not anything is dropped; the
flight branch of that figure (a flight file's level may hold a rotation part) checked against the written parameters
applied as ArduPilot applies them; px4_compose's combined refusal honours --allow-rotation-loss; custom angles carry
no float noise; auto's choice is ``core.firmware.auto_writes_entry`` alone."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.core.firmware import DEFAULT_EXPORT_PART, ROTATION_PART_FROM, auto_writes_entry
from compasscal.export import ExportOptions, PredictedErrorRefused, ResidualRefused, export_calibration
from compasscal.export.firmware_input import EntryCost, _enum_cost, firmware_input
from _support.export_helpers import make_cal
from test_export_ardupilot import load_param_file
from test_export_firmware_input import ardupilot_log_cal
from test_export_mounting import ardupilot_field, mounted
from test_export_px4_compose import diagonal_only_residual

DIP_DEG = 60.0
OFF_DEG = 1.0   # about x off entry NONE: ~tan(60 deg) x 1 deg = 1.7 deg of heading at level, under the 3 deg limit


def _flight_cal(level: float, params_part: float, part_from: str | None, custom: str | None = None):
    """A flight calibration of an ArduPilot log (COMPASS_ORIENT 0; ``custom``: the custom-angle parameter its
    firmware has, None: none, so auto writes the entry) 1 deg off the entry, stating ``level`` of which
    ``params_part`` is the parameters' part, the rest a rotation part counted from ``part_from``."""
    base = make_cal(matrix=Rotation.from_euler("x", OFF_DEG, degrees=True).as_matrix(), frame="accelerometer")
    cal, _ = ardupilot_log_cal(base, orient=0, custom=custom)
    flight = {"format": "dataflash", "instance": 0, **({ROTATION_PART_FROM: part_from} if part_from else {})}
    quality = make_cal(quality={"dip_deg": DIP_DEG, "predicted_heading_error_deg": {
        "level": level, "tilt30": None, "level_from_parameters": params_part}}).quality
    return replace(cal, quality=quality, metadata={**cal.metadata, "flight": flight})


def _firmware_worst_deg(cal, p) -> float:
    """The worst heading change over yaw at level (dip DIP_DEG) between the calibration and the written parameters
    as ArduPilot applies them (COMPASS_ORIENT, then offsets and matrix) to the same raw readings."""
    psi = np.radians(np.arange(0.0, 360.0, 0.1))
    dip = math.radians(DIP_DEG)
    body = cal.field_strength * np.stack([math.cos(dip) * np.cos(psi), -math.cos(dip) * np.sin(psi),
                                          np.full_like(psi, math.sin(dip))], 1)
    raw = cal.invert(body)
    fw, ours = ardupilot_field(raw * 10.0, p), cal.apply(raw) * 10.0   # uT -> mGauss
    d = np.degrees(np.arctan2(-fw[:, 1], fw[:, 0]) - np.arctan2(-ours[:, 1], ours[:, 0]))
    return float(np.max(np.abs((d + 180.0) % 360.0 - 180.0)))


def _as_written(notes) -> float:
    (note,) = [n for n in notes if "predicted heading error as written" in n]
    return float(note.split("predicted heading error as written ")[1].split(" deg")[0])


def _export(cal, path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return export_calibration(cal, "ardupilot", path, options=ExportOptions(**kw))


@pytest.mark.parametrize("part_from", ["rotation_left", None])
def test_a_flight_level_holding_a_models_rotation_part_adds_the_exports_drop(tmp_path, part_from):
    """The flight's level 2.0 deg = its parameters' 1.0 with 1.73 deg of a better rotation model the firmware cannot
    take (flight.rotation_left): an error of the calibration itself. The default export drops the 1 deg off the
    entry on top of it: the figure as written is sqrt(2.0^2 + worst^2), worst measured from the written parameters;
    it was max(2.0, sqrt(1.0^2 + worst^2)) = 2.0, as if the flight's part were the export's own drop. A file that
    does not say what its part is (None: older files) is counted so too (never under)."""
    cal = _flight_cal(2.0, 1.0, part_from)
    notes = _export(cal, tmp_path / "f.param")
    p = load_param_file(tmp_path / "f.param")
    assert p["COMPASS_ORIENT"] == 0
    worst = _firmware_worst_deg(cal, p)
    assert 1.5 < worst < 2.0
    assert _as_written(notes) == pytest.approx(math.hypot(2.0, worst), abs=0.01)


def test_a_flight_level_holding_the_default_exports_drop_counts_it_once(tmp_path):
    """Where the flight's rotation part is the default export's own drop (flight.rotation_left.export_left), export
    counts its drop in its place: sqrt(1.0^2 + worst^2), not below what the flight stated (2.0)."""
    cal = _flight_cal(2.0, 1.0, DEFAULT_EXPORT_PART)
    notes = _export(cal, tmp_path / "f.param")
    worst = _firmware_worst_deg(cal, load_param_file(tmp_path / "f.param"))
    assert _as_written(notes) == pytest.approx(max(2.0, math.hypot(1.0, worst)), abs=0.01)
    assert any("the flight's own count of the export's drop taken out" in n for n in notes)


def test_the_limit_judges_the_calibrations_own_error_whether_or_not_anything_is_dropped(tmp_path):
    """A calibration accepted at --max-heading-error 5 stating 4 deg, exported with the default 3: the firmware would
    apply 4 deg whatever the file drops, so export refuses it naming that error and the limit, with nothing dropped
    (it wrote it silently) as with a drop, and --allow-rotation-loss does not waive it; at 5 it is written."""
    _, truth = mounted(0.0, 0.0, 0.0)
    exact, _ = ardupilot_log_cal(truth, orient=0)
    stated = make_cal(quality={"dip_deg": DIP_DEG, "predicted_heading_error_deg": {
        "level": 4.0, "tilt30": 4.5}}).quality
    for cal in (replace(exact, quality=stated), replace(_flight_cal(4.0, 4.0, None), quality=stated)):
        for kw in ({}, {"allow_rotation_loss": True}):
            with pytest.raises(PredictedErrorRefused, match=r"own predicted heading error 4\.00 deg .*above "
                                                            r"--max-heading-error 3 deg") as e:
                _export(cal, tmp_path / "no.param", **kw)
            assert e.value.exit_code == 3 and "--max-heading-error 4" in str(e.value)
            assert not (tmp_path / "no.param").exists()
        _export(cal, tmp_path / "yes.param", max_heading_error_deg=5.0)
        assert (tmp_path / "yes.param").exists()


def test_auto_decides_in_one_function_on_a_typed_cost():
    """``_enum_cost`` gives a typed EntryCost and ``auto_writes_entry`` alone decides: the entry where the firmware
    takes no custom angles, where its figure as written is within the limit, or where the calibration's own error is
    above the limit already (custom angles cannot cure that); custom angles otherwise."""
    assert auto_writes_entry(False, 9.0, 0.5, 3.0)
    assert auto_writes_entry(True, 2.9, 0.5, 3.0)
    assert not auto_writes_entry(True, 3.1, 0.5, 3.0)
    assert auto_writes_entry(True, 3.6, 3.5, 3.0)
    assert not auto_writes_entry(True, 3.1, None, 3.0)
    cost = _enum_cost(firmware_input(_flight_cal(2.0, 2.0, None, custom="CUST_ROT_ENABLE"), "ardupilot"))
    assert isinstance(cost, EntryCost) and cost.stated_deg == pytest.approx(2.0)
    assert cost.judged_deg == pytest.approx(math.hypot(2.0, 1.732), abs=0.01) and "as written" in cost.text


@pytest.mark.parametrize("rpy", [(0.0, 6.0, 0.0), (0.0, 0.0, 6.0), (180.0, 6.0, 0.0)])
def test_custom_angles_below_a_float32_parameters_resolution_are_written_as_zero(tmp_path, rpy):
    """The exact angles of a mounting about one axis: the others were written as float noise (1e-8 deg here,
    -7e-15 from a composed fit), now 0 as every parameter below its resolution (options.below_resolution_as_zero)."""
    _, truth = mounted(*rpy)
    cal, _ = ardupilot_log_cal(truth, orient=0)
    _export(cal, tmp_path / "c.param")
    lines = dict(ln.split(",") for ln in (tmp_path / "c.param").read_text().splitlines()
                 if ln.startswith("CUST_ROT1_"))
    written = [float(lines[f"CUST_ROT1_{a}"]) for a in ("ROLL", "PITCH", "YAW")]
    assert written == [a if abs(a) > 1.0 else 0.0 for a in (-180.0 if rpy[0] else 0.0, *rpy[1:])]
    assert all(lines[f"CUST_ROT1_{a}"] in ("0", "6", "-180") for a in ("ROLL", "PITCH", "YAW"))


def test_px4_composes_a_drop_over_the_limit_with_allow_rotation_loss(tmp_path):
    """A diagonal-only PX4 firmware: the composed scale's dropped off-diagonals and rotation over the limit are
    refused, and written with --allow-rotation-loss, its cost stated (it was refused whatever the flag said)."""
    cal = diagonal_only_residual()
    with pytest.raises(ResidualRefused, match="--allow-rotation-loss writes it anyway"):
        export_calibration(cal, "px4", tmp_path / "no.params")
    assert not (tmp_path / "no.params").exists()
    notes = export_calibration(cal, "px4", tmp_path / "p.params", options=ExportOptions(allow_rotation_loss=True))
    assert (tmp_path / "p.params").exists()
    assert any("written anyway: --allow-rotation-loss" in n and "the diagonal scale is written" in n for n in notes)
