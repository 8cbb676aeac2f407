"""The right compass, never a wiped one: export writes the slot the calibration was recorded from (with the
sensor's device id), restates the onboard calibration for an identity, and carries the measured lag. Each case
applies the firmware's own formula (AP_Compass_Backend::correct_field, calibration::Magnetometer::Correct) to the
parameters written."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.cli.main import main
from compasscal.core.errors import ExportError
from compasscal.export import export_calibration, export_calibrations, export_text
from compasscal.export.compass import describe_device_id
from _support.export_helpers import S_UT, make_cal, raw_samples, rel_diff
from _support.shared_data import shared_data
from test_export_ardupilot import ardupilot_correct_field, load_param_file
from test_export_px4 import load_qgc_params, px4_correct

# an I2C compass: bus type 1, bus 1, address 0x1e, driver type 0x0d (the fields of AP_HAL::Device's DeviceStructure)
DEV_A = 1 | (1 << 3) | (0x1E << 8) | (0x0D << 16)
DEV_B = 2 | (4 << 3) | (0x00 << 8) | (0x11 << 16)
INTERFERENCE = {"signal": "current", "coefficients": [0.2, -0.1, 0.05], "units": "uT per A"}


def logged(autopilot, instance, device_id=None, slot=None, onboard=None, **kw):
    """A calibration as fitted to a log of ``autopilot``, compass ``instance`` (0-based)."""
    prov = {"source_format": "dataflash" if autopilot == "ardupilot" else "ulog", "autopilot": autopilot,
            "instance": instance, "device_id": device_id, "axes": {"mag": "frd", "accel": "frd"},
            "onboard_calibration_applied": False, "onboard_parameters": onboard or {}}
    if slot is not None:
        prov["calibration_slot"] = slot
    return make_cal(metadata={"provenance": prov}, **kw)


def test_ardupilot_second_compass_goes_to_the_second_slot_only(tmp_path):
    cal = logged("ardupilot", 1, DEV_A, interference=INTERFERENCE)
    export_calibration(cal, "ardupilot", tmp_path / "c.param")
    p = load_param_file(tmp_path / "c.param")
    assert {f"COMPASS_{k}2_{a}" for k in ("OFS", "DIA", "ODI", "MOT") for a in "XYZ"} <= set(p)
    assert p["COMPASS_MOTCT"] == 2
    assert not [k for k in p if k.startswith(("COMPASS_OFS_", "COMPASS_DIA_", "COMPASS_ODI_", "COMPASS_MOT_"))]
    raw = raw_samples(cal)
    amps = np.linspace(0, 30, raw.shape[0])
    mot = np.array([p[f"COMPASS_MOT2_{a}"] for a in "XYZ"])
    firmware = ardupilot_correct_field(raw * 10, p, "2") + amps[:, None] * mot
    assert rel_diff(firmware, cal.apply(raw, amps) * 10) <= 1e-6
    text = (tmp_path / "c.param").read_text()
    # the file says which physical compass, in both numberings, and the device id (COMPASS_DEV_ID is read-only)
    assert "ArduPilot compass 2 (1-based" in text and "log instance 1 (0-based)" in text
    assert f"COMPASS_DEV_ID2 = {DEV_A} (I2C bus 1, address 0x1e, type 0x0d)" in text
    assert "COMPASS_DEV_ID" not in p


def test_explicit_other_slot_is_written_with_a_warning(tmp_path):
    cal = logged("ardupilot", 1, DEV_A)
    with pytest.warns(UserWarning, match="is of ArduPilot compass 2 .* written to compass 1"):
        export_calibration(cal, "ardupilot", tmp_path / "c.param", instance=1)


def test_onboard_device_id_of_another_sensor_is_refused(tmp_path):
    cal = logged("ardupilot", 1, DEV_A, onboard={"COMPASS_DEV_ID2": DEV_B})
    with pytest.raises(ExportError, match="COMPASS_DEV_ID2 is .* not the calibrated sensor's"):
        export_calibration(cal, "ardupilot", tmp_path / "c.param")
    assert not (tmp_path / "c.param").exists()


def test_instance_of_another_logged_sensor_is_refused_naming_both_and_the_right_slot(tmp_path):
    """The referee's case (dronekit_la_log171, flight --instance all): the file records every compass's
    COMPASS_DEV_IDn (``scale_parameters``), so writing compass 2's calibration into slot 1, the device DEV_B, is
    refused (exit 2) naming both ids and the --instance that is its own; nothing is written."""
    cal = logged("ardupilot", 1, DEV_A, onboard={"COMPASS_DEV_ID2": DEV_A})
    prov = {**cal.metadata["provenance"], "parameter_slot": 1,
            "scale_parameters": {"COMPASS_DEV_ID": DEV_B, "COMPASS_DEV_ID2": DEV_A, "COMPASS_DEV_ID3": 0}}
    cal = replace(cal, metadata={"provenance": prov})
    with pytest.raises(ExportError, match=rf"COMPASS_DEV_ID is {DEV_B} .*not the calibrated sensor's {DEV_A} "
                                          r".*export with --instance 2 \(COMPASS_DEV_ID2 is"):
        export_calibration(cal, "ardupilot", tmp_path / "c.param", instance=1)
    assert not (tmp_path / "c.param").exists()
    cal.save(tmp_path / "cal.json")
    assert main(["export", str(tmp_path / "cal.json"), "--format", "ardupilot", "--instance", "1",
                 "-o", str(tmp_path / "c.param")]) == 2
    assert not (tmp_path / "c.param").exists()
    export_calibration(cal, "ardupilot", tmp_path / "c.param", instance=2)   # its own slot: written, no warning
    assert load_param_file(tmp_path / "c.param")["COMPASS_OFS2_X"] == -cal.offset[0] * 10
    # slot 3 is empty on the logged vehicle (device id 0): not another sensor's, so only the warning
    with pytest.warns(UserWarning, match="is of ArduPilot compass 2 .* written to compass 3"):
        export_calibration(cal, "ardupilot", tmp_path / "c3.param", instance=3)


def test_px4_slot_and_device_id(tmp_path):
    cal = logged("px4", 1, DEV_B, slot=1, units="gauss", offset=(0.12, -0.3, 0.05), strength=0.5,
                 interference={"signal": "current", "coefficients": [0.002, -0.001, 0.0005], "units": "gauss per A"})
    export_calibration(cal, "px4", tmp_path / "m.params")
    p = load_qgc_params(tmp_path / "m.params")          # checks every type against PX4's declarations
    assert p["CAL_MAG1_ID"] == DEV_B and isinstance(p["CAL_MAG1_ID"], int)
    assert p["CAL_MAG_COMP_TYP"] == 2 and not [k for k in p if k.startswith("CAL_MAG0")]
    raw = raw_samples(cal)
    amps = np.linspace(0, 30, raw.shape[0])
    comp = np.array([p[f"CAL_MAG1_{a}COMP"] for a in "XYZ"])
    firmware = px4_correct(raw + (amps * 0.001)[:, None] * comp, p, 1)   # power = current_a * 0.001 (kA)
    assert rel_diff(firmware, cal.apply(raw, amps)) <= 1e-6


def test_px4_slot_follows_the_device_id_match_not_the_instance(tmp_path):
    cal = logged("px4", 0, DEV_B, slot=2, units="gauss", offset=(0.1, 0.0, 0.0), strength=0.5)
    export_calibration(cal, "px4", tmp_path / "m.params")
    p = load_qgc_params(tmp_path / "m.params")
    assert p["CAL_MAG2_ID"] == DEV_B and "CAL_MAG2_XOFF" in p and "CAL_MAG0_XOFF" not in p


def test_instance_all_on_flight_calibrations(tmp_path):
    """Flight calibrations of an older file record only flight.instance / flight.format: that is enough."""
    cals = [make_cal(offset=(i, 2.0, 3.0), metadata={"flight": {"format": "dataflash", "instance": i}})
            for i in range(2)]
    paths = []
    for i, cal in enumerate(cals):
        paths.append(tmp_path / f"cal{i}.json")
        cal.save(paths[-1])
    assert main(["export", *map(str, paths), "--format", "ardupilot", "--instance", "all",
                 "-o", str(tmp_path / "all.param")]) == 0
    p = load_param_file(tmp_path / "all.param")
    assert p["COMPASS_OFS_X"] == pytest.approx(-0.0) and p["COMPASS_OFS2_X"] == pytest.approx(-10.0)


def test_instance_all_refuses_one_sensor_in_two_slots(tmp_path):
    cals = [logged("ardupilot", i, DEV_A) for i in range(2)]
    with pytest.raises(ExportError, match=f"same sensor \\(device id {DEV_A}"):
        export_calibrations(cals, "ardupilot", tmp_path / "all.param")
    assert not (tmp_path / "all.param").exists()


def test_device_id_fields():
    assert describe_device_id(DEV_B) == "SPI bus 4, address 0x00, type 0x11"


# bus types past SPI as each firmware numbers them (ArduPilot AP_HAL/Device.h BusType; PX4 device/Device.hpp
# DeviceBusType, get_device_bus_string): the same number is another bus in the other firmware
ARDUPILOT_BUS = {0: "UNKNOWN", 1: "I2C", 2: "SPI", 3: "DroneCAN/UAVCAN", 4: "SITL", 5: "MSP", 6: "SERIAL", 7: "WSPI"}
PX4_BUS = {0: "UNKNOWN", 1: "I2C", 2: "SPI", 3: "UAVCAN", 4: "SIMULATION", 5: "SERIAL", 6: "MAVLINK"}


@pytest.mark.parametrize("bus_type", range(8))
def test_bus_type_named_as_each_firmware_names_it(bus_type):
    dev = bus_type | (2 << 3) | (0x0C << 8) | (0x07 << 16)
    assert describe_device_id(dev, "ardupilot") == f"{ARDUPILOT_BUS[bus_type]} bus 2, address 0x0c, type 0x07"
    assert describe_device_id(dev, "px4") == f"{PX4_BUS.get(bus_type, 'bus type 7')} bus 2, address 0x0c, type 0x07"
    if ARDUPILOT_BUS[bus_type] != PX4_BUS.get(bus_type) and bus_type != 3:   # no firmware known: both names
        assert describe_device_id(dev).startswith(f"bus type {bus_type} (ArduPilot {ARDUPILOT_BUS[bus_type]}")


def test_parameter_files_name_the_bus_in_their_own_firmwares_terms(tmp_path):
    serial5 = 5 | (1 << 3) | (0x00 << 8) | (0x42 << 16)    # PX4 SERIAL, ArduPilot MSP
    export_calibration(logged("px4", 0, serial5, slot=0, units="gauss", offset=(0.1, 0, 0), strength=0.5),
                       "px4", tmp_path / "m.params")
    px4_text = (tmp_path / "m.params").read_text()
    assert f"CAL_MAG0_ID {serial5} (SERIAL bus 1, address 0x00, type 0x42)" in px4_text
    assert f"device id {serial5} (SERIAL bus 1" in px4_text and "MSP" not in px4_text
    export_calibration(logged("ardupilot", 0, serial5), "ardupilot", tmp_path / "c.param")
    ap_text = (tmp_path / "c.param").read_text()
    assert f"COMPASS_DEV_ID = {serial5} (MSP bus 1, address 0x00, type 0x42)" in ap_text
    assert "SERIAL bus" not in ap_text


ONBOARD = {"COMPASS_OFS2_X": 120.5, "COMPASS_OFS2_Y": -40.0, "COMPASS_OFS2_Z": 300.25,
           "COMPASS_DIA2_X": 1.02, "COMPASS_DIA2_Y": 0.99, "COMPASS_DIA2_Z": 1.01,
           "COMPASS_ODI2_X": 0.01, "COMPASS_ODI2_Y": -0.02, "COMPASS_ODI2_Z": 0.005, "COMPASS_SCALE2": 1.0}


def test_identity_of_an_undone_log_keeps_the_onboard_calibration(tmp_path):
    cal = logged("ardupilot", 1, DEV_A, onboard=ONBOARD, units="mgauss", matrix=np.eye(3), offset=(0, 0, 0),
                 strength=500.0)
    cal = replace(cal, model="identity")
    with pytest.warns(UserWarning, match="onboard parameters of this compass are written back"):
        export_calibration(cal, "ardupilot", tmp_path / "i.param")
    p = load_param_file(tmp_path / "i.param")
    for k, v in ONBOARD.items():
        assert p[k] == pytest.approx(v, rel=1e-6), k
    assert p["COMPASS_OFS2_X"] != 0


def test_identity_without_onboard_parameters_is_refused(tmp_path):
    cal = logged("ardupilot", 1, DEV_A, onboard={}, units="mgauss", matrix=np.eye(3), offset=(0, 0, 0))
    cal = replace(cal, model="identity")
    with pytest.raises(ExportError, match="would wipe the vehicle's calibration"):
        export_calibration(cal, "ardupilot", tmp_path / "i.param")


def test_px4_identity_keeps_the_onboard_calibration(tmp_path):
    onboard = {"CAL_MAG0_XOFF": 0.1, "CAL_MAG0_YOFF": -0.2, "CAL_MAG0_ZOFF": 0.05, "CAL_MAG0_XSCALE": 1.01,
               "CAL_MAG0_YSCALE": 0.98, "CAL_MAG0_ZSCALE": 1.0, "CAL_MAG0_XODIAG": 0.0, "CAL_MAG0_YODIAG": 0.01,
               "CAL_MAG0_ZODIAG": 0.0}
    cal = logged("px4", 0, DEV_B, slot=0, onboard=onboard, units="gauss", matrix=np.eye(3), offset=(0, 0, 0),
                 strength=0.5)
    cal = replace(cal, model="identity")
    with pytest.warns(UserWarning, match="written back .not zeros.: the correction the vehicle applies"):
        export_calibration(cal, "px4", tmp_path / "i.params")
    p = load_qgc_params(tmp_path / "i.params")
    for k, v in onboard.items():
        assert p[k] == pytest.approx(v, rel=1e-6, abs=1e-9), k


def test_px4_writes_the_measured_lag_as_ekf2_mag_delay(tmp_path):
    # from a vehicle's own log (provenance names its autopilot): other recordings' lags are only suggested
    # (tests/export/test_export_lag_px4.py)
    cal = make_cal(quality={"mag_lag_s": -0.0125, "lag_heading_error_deg": 0.8},
                   metadata={"provenance": {"source_format": "ulog", "autopilot": "px4", "instance": 0}})
    export_calibration(cal, "px4", tmp_path / "l.params")
    p = load_qgc_params(tmp_path / "l.params")        # EKF2_MAG_DELAY: float, ms
    assert p["EKF2_MAG_DELAY"] == pytest.approx(12.5)
    ahead = make_cal(quality={"mag_lag_s": 0.004})
    text, _ = export_text(ahead, "px4")
    assert "EKF2_MAG_DELAY not written" in text and "\tEKF2_MAG_DELAY\t" not in text


def test_ardupilot_states_what_the_unexported_lag_costs(tmp_path):
    """No parameter takes the lag, and the EKF fuses the compass as 60 ms late whatever the sensor's delay: a
    recording's lag (between its own magnetometer and gyro) does not say what that leaves on the vehicle, so the
    file states the lag's own cost as measured and the fixed delay, and no cost of the remainder."""
    cal = make_cal(quality={"mag_lag_s": -0.0125, "lag_heading_error_deg": 0.8})
    text, _ = export_text(cal, "ardupilot")
    line = next(x for x in text.splitlines() if "12.5 ms late" in x)
    assert "it costs 0.80 deg where a firmware pairs a reading with its own time" in line
    assert "60 ms late (EKF2/EKF3's fixed magDelay_ms; EKF1 40 ms)" in line and "not measured here" in line
    assert re.findall(r"costs [0-9.]+ deg", line) == ["costs 0.80 deg"]
    # a flight of an ArduPilot log was fitted at its EKF's delay: its cost is already that of the lag beyond it
    flight = make_cal(quality={"mag_lag_s": -0.0712, "lag_heading_error_deg": 0.4},
                      metadata={"flight": {"format": "dataflash", "instance": 0},
                                "provenance": {"source_format": "dataflash", "autopilot": "ardupilot", "instance": 0}})
    text, _ = export_text(flight, "ardupilot")
    assert "71.2 ms late against the logged attitude" in text and "the lag beyond it costs up to 0.40 deg" in text
    assert "assumed" not in text.split("71.2 ms late")[1].split("\n")[0]


def test_flight_fit_names_its_field_source(tmp_path):
    cal = make_cal(metadata={"flight": {"format": "dataflash", "instance": 0}})
    text, _ = export_text(cal, "ardupilot")
    assert "records no site" not in text and "along the flight's track" in text


def test_matlab_gives_magcal_a_b_expmfs(tmp_path):
    """MATLAB magcal: C = (D - b) * A on row vectors, |C| = expmfs."""
    cal = make_cal(matrix=S_UT @ np.array([[0.99, -0.14, 0], [0.14, 0.99, 0], [0, 0, 1.0]]))
    export_calibration(cal, "matlab", tmp_path / "cal.m")
    code = "".join(line for line in (tmp_path / "cal.m").read_text().splitlines(True) if not line.startswith("%"))

    def value(name):   # MATLAB's "name = [r1; r2; ...];": rows split by ';', entries by blanks
        body = re.search(rf"^{name} = (\[[^\]]*\]|[^;]*);", code, re.M).group(1).strip("[]")
        return np.array([[float(x) for x in row.split()] for row in body.split(";")])

    a, b, expmfs = value("A"), value("b"), value("expmfs")
    assert a.shape == (3, 3) and b.shape == (1, 3)
    d = raw_samples(cal)
    assert np.allclose((d - b) @ a, cal.apply(d), atol=1e-12)
    assert expmfs.item() == pytest.approx(cal.field_strength)


def test_px4_instance_all_writes_one_mag_delay(tmp_path):
    a = logged("px4", 0, DEV_A, slot=0, units="gauss", offset=(0.1, 0, 0), strength=0.5,
               quality={"mag_lag_s": -0.01})
    b = logged("px4", 1, DEV_B, slot=1, units="gauss", offset=(0, 0.1, 0), strength=0.5,
               quality={"mag_lag_s": -0.02})
    with pytest.warns(UserWarning, match="EKF2_MAG_DELAY is one per vehicle"):
        export_calibrations([a, b], "px4", tmp_path / "all.params")
    lines = [ln for ln in (tmp_path / "all.params").read_text().splitlines() if "\tEKF2_MAG_DELAY\t" in ln]
    assert len(lines) == 1 and lines[0].split("\t")[3] == "10"
    p = load_qgc_params(tmp_path / "all.params")
    assert p["CAL_MAG0_ID"] == DEV_A and p["CAL_MAG1_ID"] == DEV_B


def test_instance_all_refuses_mixed_compensation_signals(tmp_path):
    a = logged("px4", 0, DEV_A, slot=0, units="gauss", interference={**INTERFERENCE, "units": "gauss per A"})
    b = logged("px4", 1, DEV_B, slot=1, units="gauss",
               interference={**INTERFERENCE, "signal": "throttle", "units": "gauss per unit throttle"})
    with pytest.raises(ExportError, match="one CAL_MAG_COMP_TYP for every compass"):
        export_calibrations([a, b], "px4", tmp_path / "all.params")


def test_ardupilot_integer_parameters_are_written_as_integers(tmp_path):
    """AP_Int8 parameters (COMPASS_ORIENTn, COMPASS_MOTCT, CUST_ROT_ENABLE; AP_Compass.cpp / AP_CustomRotations)
    as whole numbers, and the read-only COMPASS_DEV_IDn never written (only named in a comment)."""
    from _support.export_helpers import rotation
    cal = logged("ardupilot", 1, DEV_A, interference=INTERFERENCE, matrix=rotation([0, 0, 1], 30) @ S_UT,
                 frame="accelerometer", onboard={"COMPASS_ORIENT2": 0, "COMPASS_EXTERN2": 1})
    for rot in ("enum", "custom"):
        from compasscal.export import ExportOptions
        text, _ = export_text(cal, "ardupilot", options=ExportOptions(rotation=rot, allow_rotation_loss=True))
        values = dict(ln.split(",") for ln in text.splitlines() if ln and not ln.startswith("#"))
        ints = {k: v for k, v in values.items() if k.startswith(("COMPASS_ORIENT", "COMPASS_MOTCT", "CUST_ROT_ENABLE"))}
        assert ints and all(v.lstrip("-").isdigit() for v in ints.values()), ints
        assert not [k for k in values if k.startswith("COMPASS_DEV_ID")]


def test_older_flight_file_does_not_write_a_rotation_it_cannot_place(tmp_path):
    """A flight calibration of a DataFlash log without provenance: the readings already had COMPASS_ORIENTn (or,
    internal, AHRS_ORIENTATION) applied, which the file does not record, so a fitted rotation is not written as
    COMPASS_ORIENT (on an internal compass it would be ignored; on an external one it replaces the orientation)."""
    from _support.export_helpers import rotation
    from compasscal.export import ExportOptions, RotationLossError
    cal = make_cal(matrix=rotation([0, 0, 1], 4.0) @ S_UT, frame="accelerometer",
                   metadata={"flight": {"format": "dataflash", "instance": 0}})
    with pytest.raises(RotationLossError, match="does not record the log's orientation parameters"):
        export_text(cal, "ardupilot", options=ExportOptions(rotation="custom"))
    text, _ = export_text(cal, "ardupilot", options=ExportOptions(allow_rotation_loss=True))
    assert "COMPASS_ORIENT," not in text and "CUST_ROT" not in text


def test_site_rescaling_also_scales_the_motor_offsets(tmp_path):
    """With a recorded site the iron correction is rescaled to the model's intensity (as fix_radius does); the
    motor offsets, added after the matrix, must be rescaled with it or the compensation is off by that ratio."""
    prov = {"source_format": "csv", "autopilot": None, "axes": {"mag": "frd", "accel": "frd"},
            "site": {"lat_deg": 47.4, "lon_deg": 8.5, "alt_km": 0.4, "date": "2026-06-01"}}
    cal = make_cal(strength=40.0, interference=INTERFERENCE, metadata={"provenance": prov})
    export_calibration(cal, "ardupilot", tmp_path / "s.param")
    p = load_param_file(tmp_path / "s.param")
    raw = raw_samples(cal)
    amps = np.linspace(0, 30, raw.shape[0])
    mot = np.array([p[f"COMPASS_MOT_{a}"] for a in "XYZ"])
    firmware = ardupilot_correct_field(raw * 10, p) + amps[:, None] * mot
    scale = np.median(np.linalg.norm(ardupilot_correct_field(raw * 10, p), axis=1)) / (cal.field_strength * 10)
    assert abs(scale - 1.0) > 0.05                       # the site's intensity is not the fitted 40 uT
    assert rel_diff(firmware, cal.apply(raw, amps) * 10 * scale) <= 1e-6


def test_a_sensor_no_logged_slot_holds_is_refused_without_pointing_back_at_the_same_slot(tmp_path):
    """The log's priority names DEV_A but no COMPASS_DEV_IDn is DEV_A (the reader fell back to slot 0, DEV_B's):
    the refusal must not suggest the slot it refused, nor "without --instance" (that slot again); it names the
    slots no other sensor held, and one of those is written."""
    cal = logged("ardupilot", 0, DEV_A, onboard={"COMPASS_DEV_ID": DEV_B})
    prov = {**cal.metadata["provenance"], "parameter_slot": 0,
            "scale_parameters": {"COMPASS_PRIO1_ID": DEV_A, "COMPASS_DEV_ID": DEV_B, "COMPASS_DEV_ID2": 0,
                                 "COMPASS_DEV_ID3": 0}}
    cal = replace(cal, metadata={"provenance": prov})
    for instance in (None, 1):
        with pytest.raises(ExportError, match=rf"no COMPASS_DEV_IDn in the log is {DEV_A}.*--instance \(2 or 3") as e:
            export_calibration(cal, "ardupilot", tmp_path / "c.param", instance=instance)
        assert "--instance 1" not in str(e.value) and "without --instance" not in str(e.value)
    assert not (tmp_path / "c.param").exists()
    export_calibration(cal, "ardupilot", tmp_path / "c.param", instance=2)
    assert load_param_file(tmp_path / "c.param")["COMPASS_OFS2_X"] == -cal.offset[0] * 10
    full = {**prov, "scale_parameters": {**prov["scale_parameters"], "COMPASS_DEV_ID2": 1, "COMPASS_DEV_ID3": 2}}
    with pytest.raises(ExportError, match="every slot holds another sensor"):
        export_calibration(replace(cal, metadata={"provenance": full}), "ardupilot", tmp_path / "c.param")
