"""ArduPilot export writes COMPASS_SCALEn only where the log's firmware has it: the parameter arrived in ArduPilot
4.0 (PR #12899), so dronekit_la_log171.bin (ArduCopter 3.3, whose parameter list holds COMPASS_DEV_ID* but no
COMPASS_SCALE*) gets none, and the file's header says what is not written and why; a 4.x log (ArduPlane 4.2.3)
still gets COMPASS_SCALE = 1."""

from __future__ import annotations

import pytest

from compasscal.core.firmware import ardupilot_lacks_compass_scale
from compasscal.export import ExportOptions, export_calibration
from compasscal.flight.workflow import run_flight, to_calibration
from _support.shared_data import shared_data
from test_export_ardupilot import load_param_file


def _exported(tmp_path, log: str, **flight):
    result = run_flight(shared_data(f"logs/{log}"), **flight)
    r = result.compasses[0]
    cal = to_calibration(r.fit, r.samples, result.log, 0)
    out = tmp_path / "c.param"
    export_calibration(cal, "ardupilot", out, options=ExportOptions(
        max_heading_error_deg=flight.get("max_heading_error_deg", 3.0)))
    return cal, load_param_file(out), out.read_text()


def test_arducopter_3_3_gets_no_compass_scale_and_the_header_says_why(tmp_path):
    cal, params, text = _exported(tmp_path, "dronekit_la_log171.bin")
    assert ardupilot_lacks_compass_scale(cal.metadata["provenance"])
    assert not any(k.startswith("COMPASS_SCALE") for k in params)
    assert {"COMPASS_OFS_X", "COMPASS_DIA_X", "COMPASS_ODI_X"} <= set(params)
    assert "# COMPASS_SCALE is not written: the log's parameters hold no COMPASS_SCALEn" in text
    assert "field *= SCALE" not in text


def test_arduplane_4_2_still_gets_compass_scale(tmp_path):
    cal, params, text = _exported(tmp_path, "arduplane_423_center_0003.bin", max_heading_error_deg=20.0)
    assert not ardupilot_lacks_compass_scale(cal.metadata["provenance"])
    assert params["COMPASS_SCALE"] == pytest.approx(1.0)
    assert "is not written" not in text


@pytest.mark.parametrize("prov, lacks", [
    ({"autopilot": "ardupilot", "scale_parameters": {"COMPASS_DEV_ID": 1.0}}, True),
    ({"autopilot": "ardupilot", "scale_parameters": {"COMPASS_DEV_ID": 1.0, "COMPASS_SCALE": 0.0}}, False),
    ({"autopilot": "ardupilot", "scale_parameters": {"COMPASS_DEV_ID": 1.0, "COMPASS_PRIO1_ID": 1.0}}, False),  # 4.1+
    ({"autopilot": "ardupilot", "scale_parameters": {}}, False),        # the log recorded no parameters: unknown
    ({"autopilot": "ardupilot"}, False),                                # a file predating scale_parameters
    ({"autopilot": "px4", "scale_parameters": {"COMPASS_DEV_ID": 1.0}}, False)])
def test_lacks_only_where_the_log_says(prov, lacks):
    assert ardupilot_lacks_compass_scale(prov) is lacks
