"""`flight` counts the default export's drop on export's own figure (exprule): ``rotation_left.export_left`` asks
``core.firmware.auto_writes_entry`` with the entry's cost and the fit's predicted error in quadrature, as
``export.firmware_input.resolve_rotation`` does, so flight counts the entry's drop exactly where the default export
writes the entry and counts none where export takes custom angles (on the drop alone it counted a drop the export
did not make wherever the fit's own error tipped export to custom angles: the prediction stated too high). The
simulated compass mounted at ROTATION_YAW_45 + 0.5 deg on a firmware with CUST_ROT_ENABLE (test_export_drop_counted);
the fit's own figure is set either side of where sqrt(own^2 + cost^2) crosses the 3 deg limit."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import pytest

from compasscal.core.firmware import DEFAULT_EXPORT_PART, ROTATION_PART_FROM, carried_frames, nearest_entry
from compasscal.core.limits import DEFAULT_DIP_DEG, MAX_HEADING_ERROR_DEG
from compasscal.export.writer import export_text
from compasscal.flight import workflow
from compasscal.flight.rotation_left import export_left
from compasscal.geometry.rotations import polar_decomposition

from _support.shared_data import shared_data
from test_enum_snap import _run
from test_export_drop_counted import _custom_log


@pytest.mark.parametrize("side", [-0.02, 0.02])
def test_flight_counts_the_entrys_drop_exactly_where_the_default_export_writes_the_entry(monkeypatch, side):
    log, _, _ = _custom_log(0)
    r = _run(monkeypatch, log).compasses[0]
    prov = workflow.flight_provenance(log, 0)
    fate = workflow._fate(prov, r.fit.structure)
    left_m, right_m = carried_frames(prov, fate.orient)
    cost = nearest_entry(left_m @ polar_decomposition(r.fit.W)[0] @ right_m, DEFAULT_DIP_DEG)[3]
    assert 0.2 < cost < 1.5   # what the entry drops (0.5 deg of yaw and the fit's tilt): within the limit alone
    own = math.sqrt(MAX_HEADING_ERROR_DEG ** 2 - cost ** 2) + side
    fit = replace(r.fit, predicted_heading_error_deg=own, prediction_parts={})
    left = export_left(fit, workflow.fitted_samples(fit, r.samples), prov, fate)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        text, _ = export_text(workflow.to_calibration(fit, r.samples, log, 0), "ardupilot")
    custom = "COMPASS_ORIENT,101" in text.splitlines()
    assert custom == (side > 0)             # export: custom angles only where the entry's figure is over 3 deg
    assert (left == {}) == custom           # flight: counts the entry's drop exactly where export writes it
    if left:
        assert left[ROTATION_PART_FROM] == DEFAULT_EXPORT_PART and left["rms_deg"] > 0.0


def test_a_firmware_without_custom_angles_is_not_told_to_use_them():
    """px4_esc_status_log.ulg (PX4 1.9: no CAL_MAGn_ROLL, so no custom rotation): flight chose the rotation model and
    advised `--rotation custom`, which that firmware refuses too; now it says the firmware takes none, that export
    writes the nearest entry (judged), and the fixes for that firmware."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = workflow.run_flight(shared_data("logs/px4_esc_status_log.ulg"))
    (r,) = result.compasses.values()
    assert r.fit.structure == "rotation"
    said = [w for w in r.calibration.warnings if "rotation is written exactly only as custom angles" in w]
    assert len(said) == 1 and "--rotation custom" not in said[0]
    assert "which this log's firmware does not take" in said[0] and "CAL_MAG0_ROLL" in said[0]
    assert "PX4 CAL_MAGn_ROT = 100" in said[0] and "ArduPilot" not in said[0]
