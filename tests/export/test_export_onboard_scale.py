"""An identity calibration restates the vehicle's onboard calibration with COMPASS_SCALEn as ArduPilot applied it:
since 4.1 the check of state slot k reads the scale of the compass of priority k+1 (``compasscal.io.dataflash.
applied_scale``), the rule the reader undid. Known truth: the firmware's own correction (``_support.ardupilot_scale``)
with the written parameters gives, on the same raw readings, the field the vehicle computed before."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from compasscal.core.errors import CalibrationFileError, ExportError
from compasscal.data.calibration import Calibration
from compasscal.data.provenance import read_provenance
from compasscal.export import export_calibration, export_calibrations
from _support.ardupilot_scale import SUFFIX, correct_field, have_scale_factor, reordered_vehicle
from _support.export_helpers import rel_diff
from test_export_ardupilot import load_param_file
from test_export_parameter_slot import reader_provenance


def identity_of(params: dict[str, float], instance: int) -> Calibration:
    """The 'identity' (keep the readings as they are) fit of MAG instance ``instance`` of a log with ``params``."""
    return Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=580.0, units="mgauss", model="identity",
                       metadata={"provenance": reader_provenance(params, instance)})


@pytest.mark.parametrize("priorities", [True, False])
@pytest.mark.parametrize("instance", [0, 1])
def test_identity_writes_back_the_scale_the_firmware_applied(tmp_path, instance, priorities):
    params = reordered_vehicle(priorities)
    cal = identity_of(params, instance)
    slot = read_provenance(cal.metadata)["parameter_slot"]
    export_calibration(cal, "ardupilot", tmp_path / "i.param")
    written = load_param_file(tmp_path / "i.param")
    sfx = SUFFIX[slot]
    assert written[f"COMPASS_SCALE{sfx}"] == 1.0 and f"COMPASS_OFS{SUFFIX[1 - slot]}_X" not in written
    raw = np.random.default_rng(3).normal(size=(300, 3)) * 400.0
    before = correct_field(raw, params, slot)
    after = correct_field(raw, {**params, **written}, slot)
    # float64 round trip of the written values (the .param text keeps them to ~1e-7 relative)
    assert rel_diff(after, before) <= 1e-6
    # the matrix carries the scale the firmware applied (1.5 or none under priorities, 1.2 or none before them)
    applied = params[f"COMPASS_SCALE{sfx}"] if have_scale_factor(params, slot) else 1.0
    assert written[f"COMPASS_DIA{sfx}_X"] == pytest.approx(applied * params[f"COMPASS_DIA{sfx}_X"], rel=1e-6)


def test_the_calibration_file_keeps_what_the_check_reads():
    prov = reader_provenance(reordered_vehicle(), 0)
    assert prov["scale_parameters"] == {k: v for k, v in reordered_vehicle().items()
                                        if k.startswith(("COMPASS_SCALE", "COMPASS_PRIO", "COMPASS_DEV_ID"))}
    with pytest.raises(CalibrationFileError, match="scale_parameters must map"):
        read_provenance({"provenance": {**prov, "scale_parameters": [1.0]}})


def fitted_of(params: dict[str, float], instance: int) -> Calibration:
    """A full fit of MAG instance ``instance``'s raw readings (an offset, a unit matrix)."""
    return Calibration(offset=np.array([30.0, -20.0, 10.0]), matrix=np.eye(3), field_strength=580.0, units="mgauss",
                       model="full", metadata={"provenance": reader_provenance(params, instance)})


def test_writing_one_compass_scale_warns_of_the_other_compass_it_turns_on(tmp_path):
    # neither compass ever had COMPASS_SCALE set (0); priority 2 (MAG instance 1) is DEV_B in state slot 0, whose
    # SCALE compass 2's check reads: writing COMPASS_SCALE = 1 makes the firmware multiply compass 2 by its SCALE2, 0
    params = {**reordered_vehicle(), "COMPASS_SCALE": 0.0, "COMPASS_SCALE2": 0.0}
    cal = fitted_of(params, 1)
    assert read_provenance(cal.metadata)["parameter_slot"] == 0
    raw = np.random.default_rng(4).normal(size=(50, 3)) * 400.0
    with pytest.warns(UserWarning, match=r"COMPASS_SCALE = 1 changes compass 2's correction: .* multiplied by 0, "
                                         r"not 1: set COMPASS_SCALE2 = 1 too"):
        export_calibration(cal, "ardupilot", tmp_path / "c.param")
    written = load_param_file(tmp_path / "c.param")
    assert written["COMPASS_SCALE"] == 1.0 and "COMPASS_SCALE2" not in written
    # what the warning says, by the firmware's own rule: compass 2's field before, and zero after loading the file
    assert np.all(np.abs(correct_field(raw, params, 1)) > 0)
    assert np.all(correct_field(raw, {**params, **written}, 1) == 0)


def test_no_such_warning_when_every_compass_is_written_or_the_scale_stays_on(tmp_path):
    params = {**reordered_vehicle(), "COMPASS_SCALE": 0.0, "COMPASS_SCALE2": 0.0}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        export_calibrations([fitted_of(params, 0), fitted_of(params, 1)], "ardupilot", tmp_path / "all.param")
        # compass 1's SCALE 1.1 -> 1: inside 0.85..1.4 both, so compass 2's check (which reads it) is unchanged
        export_calibration(fitted_of({**reordered_vehicle(), "COMPASS_SCALE": 1.1}, 1), "ardupilot",
                           tmp_path / "one.param")
    assert not [w for w in caught if "changes compass" in str(w.message)]


def test_identity_of_a_log_whose_applied_scale_is_zero_is_refused_in_one_line(tmp_path):
    # slot 0's never-set COMPASS_SCALE 0 passes the check of priority 1's (DEV_A's) 1.2: the firmware multiplied
    # the field by 0, so restating the onboard calibration would write a zero matrix. The rule is the reader's
    # (``applied_scale``), raised as the export's error here
    params = {**reordered_vehicle(), "COMPASS_SCALE": 0.0, "COMPASS_SCALE2": 1.2}
    assert have_scale_factor(params, 0)
    cal = identity_of(params, 1)
    assert read_provenance(cal.metadata)["parameter_slot"] == 0
    with pytest.raises(ExportError, match=r"^the calibration's log: ArduPilot multiplied .* COMPASS_SCALE = 0 "
                                          r"[^\n]*log again$"):
        export_calibration(cal, "ardupilot", tmp_path / "z.param")
    assert not (tmp_path / "z.param").exists()
