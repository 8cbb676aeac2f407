"""PX4's CAL_MAG_COMP_TYP is one for every magnetometer (sensor_params_mag.c ``PARAM_DEFINE_INT32(CAL_MAG_COMP_TYP,
0)``; VehicleMagnetometer.cpp feeds every slot the one power it selects): a fit's interference term writes it for
its signal, which would make another slot's nonzero CAL_MAGn_*COMP, kept on the vehicle, act per that signal (a
per-throttle term of 0.05 gauss applied per kA of current: 0.05 gauss at 1 kA, but the per-kA scale of a current
term applied per unit throttle is another size again). Refused as ArduPilot's COMPASS_MOTCT change is
(``export.motor.refuse_type_change``, one rule for both), naming the slot, its terms and the fix; written where
the other slot's terms are zero, or where the same file writes them (--instance all)."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.core.errors import ExportError
from compasscal.export import export_calibration, export_calibrations
from compasscal.export.options import ExportOptions
from compasscal.export.px4 import params_file_text
from test_export_compass import DEV_A, DEV_B, logged

#: recorded with throttle compensation (CAL_MAG_COMP_TYP 1): slot 1 (the other magnetometer) has a per-throttle term
THROTTLE_ON = {"CAL_MAG_COMP_TYP": 1, "CAL_MAG0_ID": DEV_A, "CAL_MAG0_XCOMP": 0.0, "CAL_MAG0_YCOMP": 0.0,
               "CAL_MAG0_ZCOMP": 0.0, "CAL_MAG1_XCOMP": 0.05, "CAL_MAG1_YCOMP": -0.01, "CAL_MAG1_ZCOMP": 0.0}
CURRENT_TERM = {"signal": "current", "coefficients": [0.0005, -0.0002, 0.0001], "units": "gauss per A"}


def _cal(onboard, device_id=DEV_A, slot=0, instance=0, **kw):
    return logged("px4", instance, device_id, slot=slot, onboard=onboard, units="gauss", strength=0.5,
                  offset=(0.1, -0.05, 0.2), matrix=np.eye(3), **kw)


def _params(text: str) -> dict[str, float]:
    rows = [line.split("\t") for line in text.splitlines() if line.strip() and not line.startswith("#")]
    return {name: float(value) for _, _, name, value, _ in rows}


def test_a_current_fit_over_throttle_compensation_of_another_slot_is_refused(tmp_path):
    cal = _cal(THROTTLE_ON, interference=CURRENT_TERM)
    with pytest.raises(ExportError, match=r"CAL_MAG_COMP_TYP would change from 1 \(throttle, in the log\) to 2 "
                                          r"\(current\).*CAL_MAG1_\*COMP \(0.05, -0.01, 0\) of another compass.*"
                                          r"per A.*--instance all.*--signal throttle"):
        export_calibration(cal, "px4", tmp_path / "c.params")
    assert not (tmp_path / "c.params").exists()
    cal.save(tmp_path / "cal.json")   # through the CLI: one line, exit 2, nothing written
    assert main(["export", str(tmp_path / "cal.json"), "--format", "px4", "-o", str(tmp_path / "c.params")]) == 2
    assert not (tmp_path / "c.params").exists()


def test_written_where_the_other_slots_terms_are_zero_or_written_by_the_same_file(tmp_path):
    quiet = {**THROTTLE_ON, "CAL_MAG1_XCOMP": 0.0, "CAL_MAG1_YCOMP": 0.0}
    export_calibration(_cal(quiet, interference=CURRENT_TERM), "px4", tmp_path / "q.params")
    p = _params((tmp_path / "q.params").read_text())
    assert p["CAL_MAG_COMP_TYP"] == 2 and p["CAL_MAG0_XCOMP"] == pytest.approx(-0.5)   # -1000 c, gauss per kA
    # the same log's type: nothing changes
    same = {**THROTTLE_ON, "CAL_MAG_COMP_TYP": 2}
    export_calibration(_cal(same, interference=CURRENT_TERM), "px4", tmp_path / "s.params")
    # slot 1 written by the same file (--instance all, with its own current term): its terms are the file's
    text, _ = params_file_text(_cal(THROTTLE_ON, interference=CURRENT_TERM), instance=0, written=(0, 1),
                               options=ExportOptions(motor_written=(0, 1)))
    assert "CAL_MAG_COMP_TYP\t2" in text
    first = _cal(THROTTLE_ON, interference=CURRENT_TERM)
    second = _cal(THROTTLE_ON, device_id=DEV_B, slot=1, instance=1, interference=CURRENT_TERM)
    export_calibrations([first, second], "px4", tmp_path / "all.params")
    text = (tmp_path / "all.params").read_text()
    p = _params(text)
    assert p["CAL_MAG_COMP_TYP"] == 2 and p["CAL_MAG1_XCOMP"] == pytest.approx(-0.5)
    assert text.count("\tCAL_MAG_COMP_TYP\t") == 1   # one per vehicle: set once in the file
    assert "# CAL_MAG_COMP_TYP 2: set once above" in text


def test_an_export_from_another_firmwares_log_names_it_properly(tmp_path):
    # "an ArduPilot log", not "a ardupilot log"
    cal = logged("ardupilot", 0, DEV_A, units="mgauss", strength=500.0)
    with pytest.raises(ExportError, match=r"calibration 1 does not record which px4 compass it is from \(it is "
                                          r"from an ArduPilot log\)"):
        export_calibrations([cal], "px4", tmp_path / "x.params")


def test_instance_all_refuses_under_a_slot_of_the_file_that_keeps_its_term(tmp_path):
    """Slot 1 of the same file has no interference term and keeps its onboard one (a ground calibration whose
    signal is not recorded): it writes no CAL_MAG1_*COMP, so the vehicle's stays and would act per kA."""
    first = _cal(THROTTLE_ON, interference=CURRENT_TERM)
    second = _cal(THROTTLE_ON, device_id=DEV_B, slot=1, instance=1)
    with pytest.raises(ExportError, match=r"CAL_MAG1_\*COMP \(0.05, -0.01, 0\).*compass 1 of this file writes no "
                                          r"CAL_MAGn_\*COMP.*compasscal flight"):
        export_calibrations([first, second], "px4", tmp_path / "all.params")
    assert not (tmp_path / "all.params").exists()


def test_another_batterys_current_is_a_change_too():
    # CAL_MAG_COMP_TYP 3 (battery 1's current) -> 2 (battery 0's): slot 1's per-kA term would follow another battery
    cal = _cal({**THROTTLE_ON, "CAL_MAG_COMP_TYP": 3}, interference=CURRENT_TERM)
    with pytest.raises(ExportError, match=r"from 3 \(current, in the log\) to 2 \(current\).*per A of another "
                                          r"battery.*without the term \(--signal none\)"):
        params_file_text(cal, instance=0)
