"""PX4 ULog reader: the real (legacy) sample, a modern sensor_mag log written here, and damaged files."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from compasscal.core.errors import LogFormatError
from compasscal.io import detect_format, read_recording
from _support.log_writers import ULogWriter, write_modern_ulog
from _support.shared_data import shared_data


def sample() -> Path:
    """The real PX4/pyulog sample log, read from ../shared/data."""
    return shared_data("logs/px4_sample.ulg")


def read_quiet(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_recording(path, **kw)


def test_real_sample_legacy_sensor_combined():
    with pytest.warns(UserWarning, match="already has PX4's onboard calibration"):
        rec = read_recording(sample())
    assert detect_format(sample()) == "ulog"
    assert rec.units == "gauss"
    assert rec.metadata["topic"] == "sensor_combined"
    assert 5000 < len(rec) < 7000  # ~100 Hz over 60 s, repeats at the IMU rate removed
    norm = np.linalg.norm(rec.mag, axis=1)
    assert 0.4 < np.median(norm) < 0.6  # gauss, mid-latitude field
    assert np.all(np.diff(rec.t_s) > 0)
    assert rec.t_s[0] == 0.0 and 55 < rec.t_s[-1] < 75
    # accel interpolated onto mag time: about 1 g of specific force, pointing up (-z in FRD) when level
    assert rec.has_accel and rec.has_gyro
    assert abs(np.nanmedian(np.linalg.norm(rec.accel_mps2, axis=1)) - 9.8) < 0.5
    assert np.nanmedian(rec.accel_mps2[:, 2]) < -9.0
    onboard = rec.metadata["onboard_calibration"]
    assert onboard["applied"] is True
    assert onboard["parameters"]["CAL_MAG0_XOFF"] == pytest.approx(0.028247, abs=1e-6)
    assert onboard["parameters"]["CAL_MAG0_YOFF"] == pytest.approx(-0.200208, abs=1e-6)
    assert rec.gps is None  # the sample has no GPS topic


def test_modern_sensor_mag_instances_accel_interpolation_and_gps(tmp_path):
    n = 30
    mag0 = np.column_stack([np.linspace(0.1, 0.3, n), np.full(n, -0.2), np.full(n, 0.4)])
    path = write_modern_ulog(tmp_path / "modern.ulg", {0: mag0, 1: 2 * mag0})
    rec = read_quiet(path)
    assert rec.metadata["topic"] == "sensor_mag" and rec.metadata["axes"] == "sensor"
    assert rec.metadata["onboard_calibration"]["applied"] is False
    np.testing.assert_allclose(rec.mag, mag0, rtol=1e-6)
    np.testing.assert_allclose(rec.t_s, np.arange(n) * 0.01, atol=1e-9)
    # sensor_accel.x = its own sample time in s: linear interpolation must return the mag sample time exactly
    np.testing.assert_allclose(rec.accel_mps2[:, 0], 1.0 + np.arange(n) * 0.01, atol=1e-6)
    np.testing.assert_allclose(rec.accel_mps2[:, 1], 2 * rec.accel_mps2[:, 0], rtol=1e-6)
    np.testing.assert_allclose(rec.gyro_rad_s[:, 2], 1.0 + np.arange(n) * 0.01, atol=1e-6)
    # first valid (fix_type 3) GPS message; 1e-7 deg ints; alt_ellipsoid mm -> km; time_utc_usec -> datetime64
    assert rec.gps.lat_deg == pytest.approx(47.3977418, abs=1e-9)
    assert rec.gps.lon_deg == pytest.approx(8.5455938, abs=1e-9)
    assert rec.gps.alt_km == pytest.approx(0.5355)
    assert rec.gps.time == np.datetime64("2023-11-14T22:13:20", "us")
    assert rec.metadata["onboard_calibration"]["index"] == 0
    rec1 = read_quiet(path, instance=1)
    np.testing.assert_allclose(rec1.mag, 2 * mag0, rtol=1e-6)
    assert rec1.metadata["onboard_calibration"]["index"] == 1  # CAL_MAG1_ID matches the device id


def test_new_gps_field_names(tmp_path):
    mag = np.tile([0.2, 0.0, 0.4], (5, 1))
    rec = read_quiet(write_modern_ulog(tmp_path / "g.ulg", {0: mag}, gps="new", accel=False))
    assert rec.gps.lat_deg == pytest.approx(47.3977418) and rec.gps.alt_km == pytest.approx(0.5355)
    assert rec.accel_mps2 is None


def test_missing_instance(tmp_path):
    path = write_modern_ulog(tmp_path / "one.ulg", {0: np.tile([0.2, 0.0, 0.4], (5, 1))})
    with pytest.raises(LogFormatError, match="no magnetometer instance 3"):
        read_quiet(path, instance=3)


def test_ulog_without_magnetometer_names_what_it_found(tmp_path):
    w = ULogWriter()
    w.format("cpuload", [("uint64_t", "timestamp"), ("float", "load")])
    w.subscribe("cpuload")
    w.data("cpuload", 0, {"timestamp": 1, "load": 0.5})
    path = w.save(tmp_path / "nomag.ulg")
    # the message lists every topic the reader accepts, sensor_combined (PX4 of 2016-2018) included
    with pytest.raises(LogFormatError, match=r"nomag.ulg: ULog has no magnetometer topic: it needs sensor_mag "
                                             r"\(raw\), vehicle_magnetometer or, in PX4 of 2016-2018 \(before "
                                             r"vehicle_magnetometer, which v1.9 logs\), "
                                             r"sensor_combined \(magnetometer_ga, instance 0 only\) "
                                             r"\(found: cpuload\)"):
        read_quiet(path)


@pytest.mark.parametrize("size", [7, 16, 300, 5000])
def test_truncated_real_ulog(tmp_path, size):
    path = tmp_path / "cut.ulg"
    path.write_bytes(sample().read_bytes()[:size])
    with pytest.raises(LogFormatError, match="cut.ulg"):
        read_quiet(path)


def test_truncated_in_the_data_still_reads_what_is_there(tmp_path):
    path = tmp_path / "half.ulg"
    path.write_bytes(sample().read_bytes()[:2_000_000])
    rec = read_quiet(path)
    assert 1000 < len(rec) < 6000


def test_truncated_ulog_warns_and_is_marked(tmp_path):
    data = sample().read_bytes()
    path = tmp_path / "half.ulg"
    path.write_bytes(data[:len(data) // 2])
    with pytest.warns(UserWarning, match=r"half.ulg: the ULog is truncated: it ends mid-message at byte \d+ of "
                                         rf"{len(data) // 2} \(\d+ bytes missing\), after 3\d\.\d\d s of "
                                         r"sensor_combined data"):
        rec = read_recording(path)
    assert rec.metadata["truncated"] is True
    assert 0 < rec.metadata["truncated_at_byte"] < len(data) // 2
    assert 2000 < len(rec) < 4000
    # the complete sample and a log cut exactly on a message boundary are not flagged
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        full = read_recording(sample())
    assert full.metadata["truncated"] is False and not any("truncated" in str(w.message) for w in caught)
    boundary = tmp_path / "boundary.ulg"
    boundary.write_bytes(data[:rec.metadata["truncated_at_byte"]])
    assert read_quiet(boundary).metadata["truncated"] is False


def test_truncated_modern_ulog_mid_header(tmp_path):
    path = write_modern_ulog(tmp_path / "m.ulg", {0: np.tile([0.2, 0.0, 0.4], (50, 1))})
    data = path.read_bytes()
    from compasscal.io.ulog import ulog_truncation
    assert ulog_truncation(path) is None
    last = 16   # start of the last message: walk the framing (uint16 size, uint8 type)
    while last + 3 + (data[last] | data[last + 1] << 8) < len(data):
        last += 3 + (data[last] | data[last + 1] << 8)
    for keep in (last + 1, last + 2, last + 3, len(data) - 1):   # inside its 3-byte header, then its payload
        short = tmp_path / f"m{keep}.ulg"
        short.write_bytes(data[:keep])
        info = ulog_truncation(short)
        # one header byte leaves the size unknown: only the rest of the header counts as missing
        assert info == {"offset": last, "size": keep, "missing": 2 if keep == last + 1 else len(data) - keep}
        with pytest.warns(UserWarning, match="truncated"):
            rec = read_recording(short)
        assert rec.metadata["truncated"] is True and 40 <= len(rec) < 50


def test_garbage_after_magic(tmp_path):
    path = tmp_path / "junk.ulg"
    path.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(range(256)) * 20)
    with pytest.raises(LogFormatError, match="junk.ulg"):
        read_quiet(path)


def test_vehicle_magnetometer_is_numbered_as_the_sensor_mag_of_its_device(tmp_path):
    # SENS_MAG_MODE 1 publishes only the selected sensor, as vehicle_magnetometer instance 0: here sensor_mag 1's
    # device. One numbering for the tool (sensor_mag's, which CAL_MAGn follow): it is instance 1's calibrated stream
    from _support.log_writers import SENSOR_MAG, ULogWriter
    from compasscal.io.ulog import read_ulog_log

    w = ULogWriter()
    w.param("CAL_MAG0_ID", 0x30001)
    w.param("CAL_MAG1_ID", 0x30002)
    w.format("sensor_mag", SENSOR_MAG)
    w.format("vehicle_magnetometer", [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                                      ("uint32_t", "device_id"), ("float[3]", "magnetometer_ga")])
    w.subscribe("sensor_mag", 0)
    w.subscribe("sensor_mag", 1)
    w.subscribe("vehicle_magnetometer", 0)
    for k in range(20):
        t = 1_000_000 + k * 10_000
        for inst in (0, 1):
            w.data("sensor_mag", inst, {"timestamp": t, "timestamp_sample": t, "device_id": 0x30001 + inst,
                                         "x": 0.1 * (inst + 1), "y": 0.0, "z": 0.4, "temperature": 20.0,
                                         "error_count": 0, "is_external": False})
        w.data("vehicle_magnetometer", 0, {"timestamp": t, "timestamp_sample": t, "device_id": 0x30002,
                                           "magnetometer_ga": [0.2, 0.0, 0.4]})
    log = read_ulog_log(w.save(tmp_path / "mode1.ulg"))
    calibrated = [s for s in log.streams if s.topic == "vehicle_magnetometer"]
    assert [(s.instance, s.device_id) for s in calibrated] == [(1, 0x30002)]
    assert [s.topic for s in log.streams_of(1)] == ["sensor_mag", "vehicle_magnetometer"]
    assert [s.topic for s in log.streams_of(0)] == ["sensor_mag"]


@pytest.mark.parametrize("flag", [True, False])
def test_sensor_mag_is_external_decides_internal_or_external(tmp_path, flag):
    # an I2C magnetometer (bus type 1: the board's bus decides, which the id does not say) and no CAL_MAGn_ROT in
    # the log: PX4 took internal/external from sensor_mag.is_external (VehicleMagnetometer.cpp Run():
    # set_device_id(report.device_id, report.is_external)); it was "not known" here
    from compasscal.data.provenance import provenance_from_recording
    from compasscal.export.firmware_input import px4_external

    i2c = 1 | (1 << 3) | (0x0E << 8) | (0x06 << 16)
    path = write_modern_ulog(tmp_path / "e.ulg", {0: np.tile([0.2, 0.0, 0.4], (30, 1))}, device_ids=(i2c, i2c + 8),
                             is_external=flag)
    rec = read_quiet(path)
    assert rec.metadata["onboard_calibration"]["is_external"] is flag
    prov = provenance_from_recording(rec, {"mag": "frd", "accel": "frd"})
    assert px4_external(prov) == (flag, f"sensor_mag.is_external = {str(flag).lower()} in the log")
    # the log's own CAL_MAG0_ROT still comes first (PX4 stores -1 for an internal one), the flag said beside it
    path = write_modern_ulog(tmp_path / "r.ulg", {0: np.tile([0.2, 0.0, 0.4], (30, 1))}, device_ids=(i2c, i2c + 8),
                             is_external=flag, params={"CAL_MAG0_ROT": -1})
    verdict, why = px4_external(provenance_from_recording(read_quiet(path), {"mag": "frd", "accel": "frd"}))
    assert verdict is False and why.startswith("CAL_MAG0_ROT = -1 in the log")
    assert ("is_external says external" in why) is flag


def test_no_is_external_field_leaves_the_verdict_to_the_rest(tmp_path):
    from compasscal.data.provenance import provenance_from_recording
    from compasscal.export.firmware_input import px4_external

    real = read_quiet(shared_data("logs/px4_sitl_tagged_params.ulg"))   # its sensor_mag has no is_external
    assert "is_external" not in real.metadata["onboard_calibration"]
    assert "is_external" not in provenance_from_recording(real, {"mag": "frd", "accel": "frd"})
    assert px4_external(provenance_from_recording(real, {"mag": "frd", "accel": "frd"}))[1].startswith("CAL_MAG0_ROT")
