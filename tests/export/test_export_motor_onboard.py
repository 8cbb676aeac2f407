"""COMPASS_MOTCT / COMPASS_MOTn when the fit has no interference term (issue 21 done-when): the file says what
becomes of the onboard compensation the log was recorded with, and never leaves a correction the fit did not
account for. The firmware's own formula (AP_Compass_Backend::correct_field, then ``field += MOTn * current``) is
applied to what is written."""

from __future__ import annotations

import json
import re
from dataclasses import replace

import numpy as np
import pytest

from compasscal.data.calibration import Calibration, CalibrationQuality
from compasscal.cli.main import main
from compasscal.core.errors import ExportError
from compasscal.export import export_calibration, export_calibrations
from compasscal.export.ardupilot import param_file_text
from _support.export_helpers import rel_diff
from _support.shared_data import shared_data
from test_export_ardupilot import ardupilot_correct_field, load_param_file
from test_export_compass import DEV_A, DEV_B, logged

#: a vehicle recorded with current compensation on: compass 2's MOT2 (mGauss per A), compass 1's MOT as well
ONBOARD_ON = {"COMPASS_MOTCT": 2.0, "COMPASS_MOT2_X": 3.0, "COMPASS_MOT2_Y": -1.5, "COMPASS_MOT2_Z": 6.0,
              "COMPASS_MOT_X": 0.0, "COMPASS_MOT_Y": 0.0, "COMPASS_MOT_Z": 0.0}


def firmware_field(p, raw_mgauss, amps, sfx="2"):
    mot = np.array([p.get(f"COMPASS_MOT{sfx}_{a}", 0.0) for a in "XYZ"])
    return ardupilot_correct_field(raw_mgauss, p, sfx) + amps[:, None] * mot


def flight_cal(onboard, signal="current", with_term=51.0, without=47.6):
    """A flight fit of log compass 1 that tested a ``signal`` term on held-back blocks and chose none."""
    cal = logged("ardupilot", 1, DEV_A, onboard=onboard, units="mgauss", offset=(120.0, -40.0, 290.0),
                 strength=580.0, matrix=np.eye(3))
    models = [{"model": "offsets", "heldout_residual_mgauss": without, "determined": True},
              {"model": "offsets + interference", "heldout_residual_mgauss": with_term, "determined": True}]
    return replace(cal, model="flight-offsets", quality=CalibrationQuality.from_dict({"models": models}),
                   metadata={**cal.metadata, "flight": {"instance": 1, "signal": signal}})


def test_compensation_off_and_no_term_tested_writes_nothing(tmp_path):
    cal = logged("ardupilot", 1, DEV_A, onboard={"COMPASS_MOTCT": 0.0, "COMPASS_MOT2_X": 0.0}, units="mgauss",
                 strength=580.0)
    export_calibration(cal, "ardupilot", tmp_path / "c.param")
    p = load_param_file(tmp_path / "c.param")
    assert not [k for k in p if k.startswith("COMPASS_MOT")]
    assert "COMPASS_MOTCT was 0 in the log" in (tmp_path / "c.param").read_text()


@pytest.mark.parametrize("signal,motct", [("current", 2), ("throttle", 1)])
def test_a_tested_term_that_was_not_chosen_is_written_as_zero(tmp_path, signal, motct):
    cal = flight_cal({"COMPASS_MOTCT": 0.0}, signal=signal)
    export_calibration(cal, "ardupilot", tmp_path / "c.param")
    p = load_param_file(tmp_path / "c.param")
    assert p["COMPASS_MOTCT"] == motct and [p[f"COMPASS_MOT2_{a}"] for a in "XYZ"] == [0.0, 0.0, 0.0]
    text = (tmp_path / "c.param").read_text()
    assert f"the fit tested a {signal} term on held-back blocks (51.0 mGauss with it, 47.6 without)" in text
    assert "motor compensation off (COMPASS_MOTCT 0)" in text


def test_switching_compensation_on_is_refused_naming_another_compass_it_activates(tmp_path):
    cal = flight_cal({"COMPASS_MOTCT": 0.0, "COMPASS_MOT_X": 4.0, "COMPASS_MOT_Y": 0.0, "COMPASS_MOT_Z": 0.0})
    with pytest.raises(ExportError, match=r"COMPASS_MOTCT would change from 0 \(off, in the log\) to 2 "
                                          r"\(current\).*nonzero COMPASS_MOT \(4, 0, 0\).*--instance all"):
        export_calibration(cal, "ardupilot", tmp_path / "c.param")
    assert not (tmp_path / "c.param").exists()


#: the referee's case: recorded with throttle compensation (COMPASS_MOTCT 1), compass 1 (the other one) with a
#: per-throttle MOT of ~50 mGauss: ~1370 mGauss at 27 A if a current fit of compass 2 switched MOTCT to 2
THROTTLE_ON = {"COMPASS_MOTCT": 1.0, "COMPASS_MOT_X": 50.7, "COMPASS_MOT_Y": -3.0, "COMPASS_MOT_Z": 2.0,
               "COMPASS_MOT2_X": 0.0, "COMPASS_MOT2_Y": 0.0, "COMPASS_MOT2_Z": 0.0}
CURRENT_TERM = {"signal": "current", "coefficients": [0.5, -0.2, 0.1], "units": "mgauss per A"}


def test_a_current_fit_over_throttle_compensation_of_another_compass_is_refused(tmp_path):
    cal = logged("ardupilot", 1, DEV_A, onboard=THROTTLE_ON, units="mgauss", offset=(120.0, -40.0, 290.0),
                 strength=580.0, matrix=np.eye(3), interference=CURRENT_TERM)
    cal.save(tmp_path / "cal.json")
    args = ["export", str(tmp_path / "cal.json"), "--format", "ardupilot", "-o", str(tmp_path / "c.param")]
    assert main(args) == 2 and not (tmp_path / "c.param").exists()
    with pytest.raises(ExportError, match=r"from 1 \(throttle.* to 2 \(current\).*COMPASS_MOT \(50.7, -3, 2\) "
                                          r".*per A.*--signal throttle"):
        export_calibration(cal, "ardupilot", tmp_path / "c.param")
    # the other compass written by the same file (--instance all): its own calibration sets its COMPASS_MOT
    text, _ = param_file_text(cal, instance=2, written=(1, 2))
    assert "COMPASS_MOTCT,2" in text
    # the other compass's term zero: nothing it changes, written
    quiet = {**THROTTLE_ON, "COMPASS_MOT_X": 0.0, "COMPASS_MOT_Y": 0.0, "COMPASS_MOT_Z": 0.0}
    cal0 = logged("ardupilot", 1, DEV_A, onboard=quiet, units="mgauss", offset=(120.0, -40.0, 290.0),
                  strength=580.0, matrix=np.eye(3), interference=CURRENT_TERM)
    export_calibration(cal0, "ardupilot", tmp_path / "c.param")
    assert load_param_file(tmp_path / "c.param")["COMPASS_MOTCT"] == 2


def test_done_when_flight_then_export_writes_the_second_compass(tmp_path):
    """issue 21: flight dronekit_la_log171.bin --instance 1 -o c.json, then export --format ardupilot --rotation
    custom writes COMPASS_MOTCT 2, COMPASS_OFS2_* and COMPASS_MOT2_* and no first-compass slot, unprompted. The
    held-back choice for compass 1 is offsets without the current term (the log was recorded with COMPASS_MOTCT 0),
    so COMPASS_MOT2 is written as 0, with the reason."""
    log = shared_data("logs/dronekit_la_log171.bin")
    assert main(["flight", str(log), "--instance", "1", "-o", str(tmp_path / "c.json"), "-q"]) == 0
    assert main(["export", str(tmp_path / "c.json"), "--format", "ardupilot", "--rotation", "custom",
                 "-o", str(tmp_path / "c.param")]) == 0
    p = load_param_file(tmp_path / "c.param")
    assert p["COMPASS_MOTCT"] == 2
    assert {f"COMPASS_{k}2_{a}" for k in ("OFS", "MOT") for a in "XYZ"} <= set(p)
    assert [k for k in p if "2" not in k] == ["COMPASS_MOTCT"]      # nothing of the first compass's slot
    cal = Calibration.load(tmp_path / "c.json")
    assert cal.interference is None and cal.metadata["flight"]["signal"] == "current"
    rng = cal.metadata["provenance"]["signal_range"]       # the flight's current, for export's motor rule
    assert rng["signal"] == "current" and 0.0 <= rng["min"] < rng["max"]
    text = (tmp_path / "c.param").read_text()
    assert "the fit tested a current term on held-back blocks" in text and "chose none" in text
    raw = np.array([[100.0, -50.0, 400.0], [-300.0, 120.0, 380.0]])
    amps = np.array([0.0, 25.0])
    assert rel_diff(firmware_field(p, raw, amps), cal.apply(raw)) <= 1e-6


def test_instance_all_writes_one_compass_motct(tmp_path, capsys):
    """COMPASS_MOTCT is one for every compass: compass 2 zeroing its compensation (a ground fit at substantial
    throttle, the log's MOTCT 1) takes compass 1's current signal rather than writing its own 1 after compass 1's 2
    (loaded last, it would make compass 1's per-A term act per unit throttle); terms of two signals are refused."""
    onboard = {**THROTTLE_ON, "COMPASS_MOT_X": 0.0, "COMPASS_MOT_Y": 0.0, "COMPASS_MOT_Z": 0.0, "COMPASS_MOT2_X": 40.0}
    kw = dict(onboard=onboard, units="mgauss", strength=580.0, matrix=np.eye(3))
    first = logged("ardupilot", 0, DEV_A, offset=(120.0, -40.0, 290.0), interference=CURRENT_TERM, **kw)
    second = logged("ardupilot", 1, DEV_B, offset=(20.0, -40.0, 90.0), **kw)
    prov = {**second.metadata["provenance"], "signal_range": {"signal": "throttle", "min": 0.1, "max": 0.9}}
    second = replace(second, metadata={"provenance": prov})
    export_calibrations([first, second], "ardupilot", tmp_path / "all.param")
    text = (tmp_path / "all.param").read_text()
    # set once (the lead's referee: three compasses wrote COMPASS_MOTCT,2 three times); the other section says so
    assert re.findall(r"^COMPASS_MOTCT,(.*)$", text, re.M) == ["2"]
    assert "# COMPASS_MOTCT 2: set once above (one for every compass)" in text
    p = load_param_file(tmp_path / "all.param")
    assert [p[f"COMPASS_MOT2_{a}"] for a in "XYZ"] == [0.0, 0.0, 0.0] and p["COMPASS_MOT_X"] != 0.0
    # --json says what the file holds
    first.save(tmp_path / "first.json")
    second.save(tmp_path / "second.json")
    capsys.readouterr()
    assert main(["export", str(tmp_path / "first.json"), str(tmp_path / "second.json"), "--instance", "all",
                 "--format", "ardupilot", "--json", "-o", str(tmp_path / "cli.param")]) == 0
    document = json.loads(capsys.readouterr().out)
    assert [c["parameters"]["COMPASS_MOTCT"] for c in document["compasses"]] == [2.0, 2.0]
    assert load_param_file(tmp_path / "cli.param") == p
    throttle = {"signal": "throttle", "coefficients": [30.0, 0.0, 0.0], "units": "mgauss per throttle"}
    with pytest.raises(ExportError, match=r"different signals \(current, throttle\) but ardupilot has one"):
        export_calibrations([first, replace(second, interference=throttle)], "ardupilot", tmp_path / "x.param")


def test_instance_all_refuses_a_motct_change_under_a_compass_of_the_file_that_keeps_its_term(tmp_path):
    """A compass of the file whose fit keeps its onboard term (a ground calibration, its throttle not recorded)
    writes no COMPASS_MOT2: the vehicle's MOT2 (40 mGauss per unit throttle) stays, and compass 1's current term
    switching COMPASS_MOTCT 1 -> 2 would make it act per A (40 mGauss per A, ~1000 mGauss at 25 A). Refused,
    naming that compass, nothing written (test_instance_all_writes_one_compass_motct: with its throttle range recorded
    large, MOT2 written as 0, the same file is written)."""
    onboard = {**THROTTLE_ON, "COMPASS_MOT_X": 0.0, "COMPASS_MOT_Y": 0.0, "COMPASS_MOT_Z": 0.0, "COMPASS_MOT2_X": 40.0}
    kw = dict(onboard=onboard, units="mgauss", strength=580.0, matrix=np.eye(3))
    first = logged("ardupilot", 0, DEV_A, offset=(120.0, -40.0, 290.0), interference=CURRENT_TERM, **kw)
    second = logged("ardupilot", 1, DEV_B, offset=(20.0, -40.0, 90.0), **kw)   # no signal range: "keep"
    with pytest.raises(ExportError, match=r"from 1 \(throttle.* to 2 \(current\).*COMPASS_MOT2 \(40, 0, 0\).*per A"
                                          r".*compass 2 of this file writes no COMPASS_MOTn.*compasscal flight"):
        export_calibrations([first, second], "ardupilot", tmp_path / "all.param")
    assert not (tmp_path / "all.param").exists()
    first.save(tmp_path / "first.json")
    second.save(tmp_path / "second.json")
    assert main(["export", str(tmp_path / "first.json"), str(tmp_path / "second.json"), "--instance", "all",
                 "--format", "ardupilot", "-o", str(tmp_path / "all.param")]) == 2
    assert not (tmp_path / "all.param").exists()
    # the kept compass alone with the log's COMPASS_MOTCT: nothing to refuse, its MOT2 left as it is
    text, _ = param_file_text(second, instance=2)
    assert "COMPASS_MOT2_* are left as they are" in text and "COMPASS_MOTCT," not in text
