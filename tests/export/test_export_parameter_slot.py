"""ArduPilot with reordered compass priorities: MAG instance I is the compass of COMPASS_PRIO{I+1}_ID, whose
COMPASS_OFSn / DIA / ODI / SCALE / MOT / ORIENT are those of the state slot whose COMPASS_DEV_IDn is that id
(``compasscal.export.compass`` quotes ArduPilot's source). The export writes that slot, and the firmware's own
formula (AP_Compass_Backend::rotate_field then correct_field) applied to the sensor's raw readings with what is
written gives the calibration."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from compasscal.core.errors import CalibrationFileError, ExportError
from compasscal.data.calibration import Calibration
from compasscal.data.provenance import provenance_from_metadata, read_provenance
from compasscal.export import export_calibration, export_calibrations, recorded_instance
from compasscal.io.dataflash import device_id, parameter_slot
from _support.export_helpers import make_cal, raw_samples, rel_diff
from test_export_ardupilot import load_param_file
from test_export_compass import DEV_A, DEV_B
from test_export_mounting import ARDUPILOT_ROTATE, ardupilot_field, mounted

DEV_C = 1 | (2 << 3) | (0x0C << 8) | (0x09 << 16)
SUFFIX = {0: "", 1: "2", 2: "3"}
NAMES = ("OFS", "DIA", "ODI", "MOT")


def reordered(state: int, orient: int = 2) -> dict[str, float]:
    """The parameters of a vehicle whose priority-1 compass (DEV_A) sits in state slot ``state`` (0-based), with
    COMPASS_ORIENT ``orient``; the other slots hold other sensors with another orientation (a decoy: written or read
    there, the export would be wrong), and COMPASS_MOTCT 2 with this compass's COMPASS_MOT active."""
    devs = [DEV_B, DEV_C]
    devs.insert(state, DEV_A)
    params = {"COMPASS_PRIO1_ID": float(DEV_A), "COMPASS_PRIO2_ID": float(devs[0] if state else devs[1]),
              "COMPASS_MOTCT": 2.0}
    for k, dev in enumerate(devs):
        sfx = SUFFIX[k]
        mine = k == state
        params.update({f"COMPASS_DEV_ID{sfx}": float(dev), ("COMPASS_EXTERNAL" if k == 0 else f"COMPASS_EXTERN{sfx}"): 1.0,
                       f"COMPASS_ORIENT{sfx}": float(orient if mine else 8),
                       **{f"COMPASS_OFS{sfx}_{a}": (5.0 if mine else -70.0) for a in "XYZ"},
                       **{f"COMPASS_MOT{sfx}_{a}": (v if mine else 0.0) for a, v in zip("XYZ", (3.0, -1.5, 6.0))}})
    return params


def reader_provenance(params: dict[str, float], instance: int = 0, signal_range=(5.0, 40.0)) -> dict:
    """The provenance the DataFlash reader's metadata gives for MAG instance ``instance`` of a log with ``params``."""
    meta = {"format": "dataflash", "instance": instance, "device_id": device_id(params, instance),
            "onboard_calibration": {"autopilot": "ardupilot", "applied": False,
                                    "parameter_slot": parameter_slot(params, instance), "parameters": params}}
    prov = provenance_from_metadata(meta, "x.bin")
    prov["signal_range"] = {"signal": "current", "min": signal_range[0], "max": signal_range[1]}
    return prov


def rotated_cal(prov: dict, orient: int = 2):
    """A calibration (with rotation) of a compass logged with COMPASS_ORIENT ``orient``: readings m = R_cur s."""
    sim, truth = mounted(0.0, 0.0, 90.0)
    r_cur = ARDUPILOT_ROTATE[orient]
    cal = make_cal(matrix=truth.matrix @ r_cur.T, offset=r_cur @ truth.offset, frame="accelerometer",
                   quality={"dip_deg": 60.0}, metadata={"provenance": prov})
    return cal, sim.recording.mag, r_cur


def slot_keys(p: dict, sfx: str) -> set[str]:
    """The per-compass parameters in ``p`` of the slot with suffix ``sfx``."""
    return {k for k in p if k.startswith(tuple(f"COMPASS_{n}{sfx}_" for n in NAMES))
            or k in (f"COMPASS_SCALE{sfx}", f"COMPASS_ORIENT{sfx}")}


@pytest.mark.parametrize("state", [1, 2])
def test_priority_1_in_another_state_slot_is_written_to_that_slot(tmp_path, state):
    params = reordered(state)
    prov = reader_provenance(params)
    assert prov["parameter_slot"] == state and prov["device_id"] == DEV_A
    cal, s_raw, r_cur = rotated_cal(prov)
    sfx = SUFFIX[state]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        export_calibration(cal, "ardupilot", tmp_path / "c.param")
    assert not [w for w in caught if "written to compass" in str(w.message)]
    p = load_param_file(tmp_path / "c.param")
    assert {f"COMPASS_{n}{sfx}_{a}" for n in NAMES for a in "XYZ"} | {f"COMPASS_SCALE{sfx}",
                                                                      f"COMPASS_ORIENT{sfx}"} == slot_keys(p, sfx)
    others = [k for o in SUFFIX.values() if o != sfx for k in slot_keys(p, o)]
    assert others == [] and p[f"COMPASS_ORIENT{sfx}"] == 2
    # the motor compensation that made the logged MOfs (this slot's MOT, at 5-40 A) is zeroed in this slot
    assert [p[f"COMPASS_MOT{sfx}_{a}"] for a in "XYZ"] == [0.0, 0.0, 0.0]
    # round trip: ArduPilot's rotate_field (COMPASS_ORIENTn) + correct_field of this slot on the sensor's raw
    # readings gives the calibration of what the reader returned (m = R_cur s)
    assert rel_diff(ardupilot_field(s_raw * 10, p, sfx), cal.apply(s_raw @ r_cur.T) * 10) <= 2e-6
    text = (tmp_path / "c.param").read_text()
    assert f"ArduPilot compass {state + 1} (1-based; parameters COMPASS_OFS{sfx}_*)" in text
    assert f"priority 1 (COMPASS_PRIO1_ID) in state slot {state + 1} (COMPASS_DEV_ID{sfx})" in text
    assert f"COMPASS_DEV_ID{sfx} = {DEV_A}" in text


def test_instance_names_the_state_slot_and_warns_with_both_numberings(tmp_path):
    # --instance 1 is state slot 0 (COMPASS_OFS_*), whose COMPASS_DEV_ID the log records as DEV_B, another sensor:
    # refused, naming both ids and the slot that is this compass's
    prov = reader_provenance(reordered(1))
    cal, s_raw, r_cur = rotated_cal(prov)
    with pytest.raises(ExportError, match=rf"COMPASS_DEV_ID is {DEV_B} .*not the calibrated sensor's {DEV_A} .*"
                                          r"--instance 2 \(COMPASS_DEV_ID2 is"):
        export_calibration(cal, "ardupilot", tmp_path / "c.param", instance=1)
    assert not (tmp_path / "c.param").exists()
    # where slot 0's device id is not recorded, it writes there, composed with the log compass's own orientation,
    # and warns with both numberings
    unknown = {k: {n: v for n, v in prov[k].items() if n != "COMPASS_DEV_ID"}
               for k in ("scale_parameters", "onboard_parameters") if k in prov}
    cal, s_raw, r_cur = rotated_cal({**prov, **unknown})
    with pytest.warns(UserWarning, match=r"is of ArduPilot compass 2 \(COMPASS_OFS2_\*; log instance 0 \(0-based\), "
                                         r"priority 1 .* written to compass 1"):
        export_calibration(cal, "ardupilot", tmp_path / "c.param", instance=1)
    p = load_param_file(tmp_path / "c.param")
    assert slot_keys(p, "2") == set() and "COMPASS_OFS_X" in p
    assert rel_diff(ardupilot_field(s_raw * 10, p, ""), cal.apply(s_raw @ r_cur.T) * 10) <= 2e-6


def test_all_compasses_each_in_its_state_slot(tmp_path):
    # priority 1 in state slot 1 and priority 2 in state slot 0: one file, each compass in its own slot
    params = reordered(1)
    cals, raws = [], []
    for instance in (0, 1):
        prov = reader_provenance(params, instance)
        cal = Calibration(offset=np.array([120.0, -40.0, 290.0]) * (1 + instance), matrix=np.eye(3),
                          field_strength=580.0, units="mgauss", model="full", metadata={"provenance": prov})
        cals.append(cal)
        raws.append(raw_samples(cal))
    assert [recorded_instance(c, "ardupilot") for c in cals] == [2, 1]
    export_calibrations(cals, "ardupilot", tmp_path / "all.param")
    p = load_param_file(tmp_path / "all.param")
    for cal, raw, sfx in zip(cals, raws, ("2", "")):
        assert rel_diff(ardupilot_field(raw, p, sfx), cal.apply(raw)) <= 1e-6


def test_identity_restates_the_onboard_calibration_of_the_state_slot(tmp_path):
    params = reordered(2)
    cal = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=580.0, units="mgauss", model="identity",
                      metadata={"provenance": reader_provenance(params, signal_range=(0.0, 0.4))})
    export_calibration(cal, "ardupilot", tmp_path / "i.param")
    p = load_param_file(tmp_path / "i.param")
    assert [p[f"COMPASS_OFS3_{a}"] for a in "XYZ"] == [5.0, 5.0, 5.0] and "COMPASS_OFS_X" not in p


def test_files_without_parameter_slot_use_the_log_instance():
    params = reordered(1)
    prov = reader_provenance(params)
    older = {k: v for k, v in prov.items() if k != "parameter_slot"}
    as_file = lambda pr: make_cal(metadata={"provenance": pr})   # noqa: E731
    assert recorded_instance(as_file(prov), "ardupilot") == 2
    assert recorded_instance(as_file(older), "ardupilot") == 1
    with pytest.raises(CalibrationFileError, match="parameter_slot must be an integer"):
        read_provenance({"provenance": {**prov, "parameter_slot": "2"}})
