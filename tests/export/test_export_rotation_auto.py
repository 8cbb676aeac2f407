"""``--rotation auto``: the nearest enum entry where it carries the rotation within the limit, custom angles only
where the entry would drop more and a custom slot is free (not AHRS_ORIENTATION's nor another compass's), each
compass of a file its own slot, and the file saying how to load CUST_ROTn_* (enable, reboot, load again)."""

from __future__ import annotations

import argparse
import warnings

import numpy as np
import pytest

from compasscal.core.errors import ExportError
from compasscal.export import ExportOptions, PredictedErrorRefused, RotationLossError, export_calibration
from compasscal.export.rotation import polar_decomposition
from compasscal.export.writer import export_calibrations
from compasscal.geometry.orientations import rotation_heading_cost_deg
from _support.export_helpers import rel_diff
from test_export_ardupilot import load_param_file
from test_export_firmware_input import ardupilot_log_cal
from test_export_mounting import ARDUPILOT_ROTATE, ardupilot_field, mounted

#: a mounting 6 deg off every enum entry: the nearest (NONE) drops all of it, ~11 deg of heading at dip 60 (more
#: than the 3 deg limit), so only custom angles carry it
OFF_GRID = (0.0, 6.0, 0.0)


def _export(tmp_path, cal, name="c.param", **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        notes = export_calibration(cal, "ardupilot", tmp_path / name, options=ExportOptions(**kw))
    return load_param_file(tmp_path / name), notes, (tmp_path / name).read_text()


def _with_params(cal, rotation=None, **params):
    """``cal``'s provenance with more logged parameters, and (``rotation``) the orientation parameters recorded."""
    prov = cal.metadata["provenance"]
    prov["onboard_parameters"].update(params)
    if rotation is not None:
        prov["rotation_parameters"] = rotation
    return cal


@pytest.mark.parametrize("rpy, value", [((0, 0, 0), 0), ((0, 0, 0.5), 0), ((0, 0, 90), 2)])
def test_auto_writes_the_enum_entry_where_it_carries_the_rotation_within_the_limit(tmp_path, rpy, value):
    sim, truth = mounted(*rpy)
    cal, r_cur = ardupilot_log_cal(truth, orient=0)   # the firmware has CUST_ROT_ENABLE (0)
    p, notes, _ = _export(tmp_path, cal)
    assert p["COMPASS_ORIENT"] == value and not any(k.startswith("CUST_ROT") for k in p)
    # known truth: what the firmware applies is the calibration up to the dropped part (0 or 0.5 deg of yaw)
    s_raw = sim.recording.mag
    firmware, ours = ardupilot_field(s_raw * 10, p), cal.apply(s_raw @ r_cur.T) * 10
    dropped = np.radians(abs(rpy[2] - {0: 0, 2: 90}[value]))
    assert rel_diff(firmware, ours) <= 2e-6 + 1.01 * dropped
    r_fit, _ = polar_decomposition(truth.matrix)
    cost = rotation_heading_cost_deg(ARDUPILOT_ROTATE[value] @ r_fit.T, 60.0)
    assert cost <= 2.5   # what auto promises: the entry's loss is within the limit


def test_auto_takes_a_free_custom_slot_and_never_the_one_ahrs_uses(tmp_path):
    sim, truth = mounted(*OFF_GRID)
    # the board uses ROTATION_CUSTOM_1 (AHRS_ORIENTATION 101, CUST_ROT1_PITCH -13): the compass gets slot 2
    cal, r_cur = ardupilot_log_cal(truth, orient=0)
    _with_params(cal, {"AHRS_ORIENTATION": 101, "COMPASS_ORIENT": 0}, CUST_ROT_ENABLE=1.0, CUST_ROT1_PITCH=-13.0)
    p, notes, text = _export(tmp_path, cal)
    assert p["COMPASS_ORIENT"] == 102 and "CUST_ROT1_PITCH" not in p and p["CUST_ROT2_PITCH"] == pytest.approx(6.0)
    s_raw = sim.recording.mag
    assert rel_diff(ardupilot_field(s_raw * 10, p), cal.apply(s_raw @ r_cur.T) * 10) <= 2e-6
    assert "reboot after loading" in text and "LOAD TWICE" not in text   # enabled in the log
    # a file without the orientation parameters: a slot whose logged angles are set counts as used
    cal2, _ = ardupilot_log_cal(truth, orient=0)
    _with_params(cal2, CUST_ROT1_PITCH=-13.0)
    p2, _, text2 = _export(tmp_path, cal2, "d.param")
    assert p2["COMPASS_ORIENT"] == 102 and "LOAD TWICE" in text2 and "load it again" in text2
    # both slots used: refused, naming what holds them, unless the loss is allowed (then the nearest entry)
    cal3, _ = ardupilot_log_cal(truth, orient=0, instance=0)
    _with_params(cal3, {"AHRS_ORIENTATION": 101, "COMPASS_ORIENT2": 102})
    with pytest.raises(RotationLossError, match="AHRS_ORIENTATION = 101.*COMPASS_ORIENT2 = 102"):
        _export(tmp_path, cal3, "e.param")
    p3, notes3, _ = _export(tmp_path, cal3, "f.param", allow_rotation_loss=True)
    assert p3["COMPASS_ORIENT"] == 0 and not any(k.startswith("CUST") for k in p3)
    with pytest.raises(ExportError, match="in use"):
        _export(tmp_path, cal3, "g.param", rotation="custom")


def test_several_compasses_get_their_own_custom_slots(tmp_path):
    sim, truth = mounted(*OFF_GRID)
    cals = [ardupilot_log_cal(truth, orient=0, instance=i)[0] for i in range(3)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        notes = export_calibrations(cals[:2], "ardupilot", tmp_path / "m.param")
    p = load_param_file(tmp_path / "m.param")
    assert (p["COMPASS_ORIENT"], p["COMPASS_ORIENT2"]) == (101, 102)
    s_raw = sim.recording.mag
    for sfx, cal in (("", cals[0]), ("2", cals[1])):
        assert rel_diff(ardupilot_field(s_raw * 10, p, sfx), cal.apply(s_raw) * 10) <= 2e-6
    assert sum("written exactly as custom angles" in n for n in notes) == 2   # the auto note, for each
    with pytest.raises(RotationLossError, match="compass 1 of this file.*compass 2 of this file") as err:
        export_calibrations(cals, "ardupilot", tmp_path / "n.param")
    assert "one at a time" not in str(err.value)
    # the older firmware's one shared COMPASS_CUS_*: a second compass needing it is refused with what to do
    old = [ardupilot_log_cal(truth, orient=0, instance=i, custom="COMPASS_CUS_ROLL")[0] for i in range(2)]
    with pytest.raises(RotationLossError, match="COMPASS_CUS_.*shared.*compass 1 of this file") as err:
        export_calibrations(old, "ardupilot", tmp_path / "o.param")
    assert "one at a time" not in str(err.value) and "--allow-rotation-loss" in str(err.value)
    assert "firmware with CUST_ROT_ENABLE (two slots)" in str(err.value)
    # compasses an entry carries: every one written, as the enum export does
    _, grid = mounted(0, 0, 90)
    three = [ardupilot_log_cal(grid, orient=0, instance=i)[0] for i in range(3)]
    export_calibrations(three, "ardupilot", tmp_path / "q.param")
    q = load_param_file(tmp_path / "q.param")
    assert [q[f"COMPASS_ORIENT{s}"] for s in ("", "2", "3")] == [2, 2, 2] and not any(k.startswith("CUST") for k in q)


def test_custom_on_an_older_file_does_not_say_the_firmware_lacks_it(tmp_path):
    _, truth = mounted(*OFF_GRID)
    cal, _ = ardupilot_log_cal(truth, orient=0, custom=None)   # no rotation_parameters: an older file
    _, notes, _ = _export(tmp_path, cal, rotation="custom")
    assert any("predates compasscal recording them" in n for n in notes)
    assert not any("so its firmware takes no custom" in n for n in notes)


def test_live_defaults_to_the_export_default_and_bad_forms_name_the_fix():
    from compasscal.cli import live

    parser = argparse.ArgumentParser()
    live.register(parser.add_subparsers())
    args = parser.parse_args(["live", "--source", "replay:x.csv"])
    assert args.rotation == ExportOptions().rotation == "auto"
    with pytest.raises(ExportError, match="use cust_rot, compass_cus or px4, or leave it unset"):
        ExportOptions(custom_kind="cust")


def test_auto_takes_custom_angles_where_the_entry_with_the_calibrations_own_error_is_over_the_limit(tmp_path):
    """Auto judges the entry as the export does (export.rotation.written_error: the drop with the calibration's own
    predicted error in quadrature), so an entry dropping 1.5 deg of yaw on a calibration stating 2.8 deg (together
    ~3.2 deg, over 3) is not chosen only to be refused (reviewer rev5: exit 3, naming --rotation custom): the
    firmware takes custom angles, so they are written, and what it applies is the calibration."""
    from dataclasses import replace
    from compasscal.data.quality_record import PredictedHeadingError
    sim, truth = mounted(0, 0, 1.5)
    cal, r_cur = ardupilot_log_cal(truth, orient=0)
    cal = replace(cal, quality=replace(cal.quality, predicted_heading_error_deg=PredictedHeadingError(
        level=2.8, tilt30=3.0, from_lag=0.0, dip_deg=60.0)))
    p, notes, _ = _export(tmp_path, cal)
    assert any(k.startswith("CUST_ROT") for k in p) and p["COMPASS_ORIENT"] != 0
    assert any("as custom angles" in n for n in notes)
    s_raw = sim.recording.mag
    assert rel_diff(ardupilot_field(s_raw * 10, p), cal.apply(s_raw @ r_cur.T) * 10) <= 2e-5
    # a calibration stating little keeps the entry (the drop alone is within the limit)
    quiet = replace(cal, quality=replace(cal.quality, predicted_heading_error_deg=PredictedHeadingError(
        level=0.5, tilt30=0.6, from_lag=0.0, dip_deg=60.0)))
    p2, _, _ = _export(tmp_path, quiet, name="q.param")
    assert p2["COMPASS_ORIENT"] == 0 and not any(k.startswith("CUST_ROT") for k in p2)


def test_auto_keeps_the_entry_where_custom_angles_cannot_cure_the_calibrations_own_error(tmp_path):
    """A calibration stating 3.5 deg (above the 3-deg limit by itself: accepted where a higher limit was given) with
    a 0.05-deg drop: custom angles would drop nothing and still leave 3.5, so auto does not move to them (they need
    CUST_ROT_ENABLE and a reboot for nothing; reviewer rev6); the export is refused naming the calibration's own
    error and the limit, not --rotation custom, as it is where nothing is dropped at all (exprule: one rule); with
    --allow-rotation-loss too (it waives a drop, never the calibration's own error); at the raised limit the entry
    is written."""
    from dataclasses import replace
    from compasscal.data.quality_record import PredictedHeadingError
    sim, truth = mounted(0, 0, 0.05)
    cal, _ = ardupilot_log_cal(truth, orient=0)
    cal = replace(cal, quality=replace(cal.quality, predicted_heading_error_deg=PredictedHeadingError(
        level=3.5, tilt30=3.6, from_lag=0.0, dip_deg=60.0)))
    for kw in ({}, {"allow_rotation_loss": True}):
        with pytest.raises(PredictedErrorRefused, match="calibration's own predicted heading error 3.50 deg") as e:
            _export(tmp_path, cal, **kw)
        assert "--rotation custom" not in str(e.value) and not (tmp_path / "c.param").exists()
        assert "above --max-heading-error 3 deg" in str(e.value)
    # the same calibration mounted exactly on the entry (nothing dropped): the same refusal, the same words
    exact, _ = ardupilot_log_cal(mounted(0, 0, 0)[1], orient=0)
    exact = replace(exact, quality=cal.quality)
    with pytest.raises(PredictedErrorRefused, match="calibration's own predicted heading error 3.50 deg"):
        _export(tmp_path, exact)
    assert not (tmp_path / "c.param").exists()
    p, _, _ = _export(tmp_path, cal, name="r.param", max_heading_error_deg=4.0)
    assert p["COMPASS_ORIENT"] == 0 and not any(k.startswith("CUST_ROT") for k in p)
