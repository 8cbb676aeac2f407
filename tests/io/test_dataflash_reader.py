"""ArduPilot DataFlash reader: the real pymavlink test log and logs written here with a known calibration."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from compasscal.core.errors import LogFormatError
from compasscal.io import detect_format, read_recording
from compasscal.io.dataflash import gps_to_utc
from _support.log_writers import DataFlashWriter, write_dataflash
from _support.shared_data import shared_data


def sample() -> Path:
    """The real pymavlink test log, read from ../shared/data."""
    return shared_data("logs/ardupilot_plane_test.BIN")


def read_quiet(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_recording(path, **kw)


def correct_field(raw, ofs, dia, odi, scale, mot=(0, 0, 0)):
    """ArduPilot's libraries/AP_Compass/AP_Compass_Backend.cpp AP_Compass_Backend::correct_field, in numpy."""
    mag = raw + ofs
    if 0.85 <= scale <= 1.4:  # have_scale_factor: COMPASS_MIN/MAX_SCALE_FACTOR
        mag = mag * scale
    mat = np.array([[dia[0], odi[0], odi[1]], [odi[0], dia[1], odi[2]], [odi[1], odi[2], dia[2]]])
    return mag @ mat.T + np.asarray(mot, dtype=float)


def test_real_sample_three_compasses():
    from pymavlink import mavutil

    assert detect_format(sample()) == "dataflash"
    # independent read of the logged (corrected) fields with pymavlink
    conn = mavutil.mavlink_connection(str(sample()))
    logged = {"MAG": [], "MAG2": [], "MAG3": []}
    params = {}
    while (m := conn.recv_match(type=["MAG", "MAG2", "MAG3", "PARM"])) is not None:
        if m.get_type() == "PARM":
            params.setdefault(m.Name, m.Value)
        else:
            logged[m.get_type()].append((m.MagX, m.MagY, m.MagZ))
    conn.close()
    for inst, kind in enumerate(("MAG", "MAG2", "MAG3")):
        rec = read_quiet(sample(), instance=inst)
        assert rec.units == "mgauss" and len(rec) == 8
        sfx = "" if inst == 0 else str(inst + 1)
        ofs = np.array([params[f"COMPASS_OFS{sfx}_{a}"] for a in "XYZ"])
        dia = np.array([params[f"COMPASS_DIA{sfx}_{a}"] for a in "XYZ"])
        odi = np.array([params[f"COMPASS_ODI{sfx}_{a}"] for a in "XYZ"])
        # re-applying ArduPilot's correction to the recovered raw readings gives back what was logged
        np.testing.assert_allclose(correct_field(rec.mag, ofs, dia, odi, params.get(f"COMPASS_SCALE{sfx}", 0)),
                                   np.asarray(logged[kind], dtype=float), atol=1e-9)
        assert rec.metadata["onboard_calibration"]["parameters"][f"COMPASS_OFS{sfx}_X"] == pytest.approx(ofs[0])
        assert rec.has_accel and abs(np.nanmedian(rec.accel_mps2[:, 2]) + 9.8) < 0.6
        assert rec.gps is not None and rec.gps.lat_deg == pytest.approx(-35.3626277)
        assert rec.gps.time == np.datetime64("2017-10-29T01:47:10", "ms")  # GWk 1973, GMS 6448000, 18 leap s
    # compass 1 has a soft-iron matrix in this log: the undo is not a mere offset subtraction
    rec0 = read_quiet(sample(), instance=0)
    assert not np.allclose(rec0.mag, np.asarray(logged["MAG"], float) - ofs_of(params, ""), atol=1.0)


def ofs_of(params, sfx):
    return np.array([params[f"COMPASS_OFS{sfx}_{a}"] for a in "XYZ"])


def test_written_log_known_raw_recovered(tmp_path):
    rng = np.random.default_rng(3)
    raw = rng.normal(0, 300, size=(40, 3)) + [150, -80, 420]
    params = {"COMPASS_OFS_X": -58.5, "COMPASS_OFS_Y": 57.125, "COMPASS_OFS_Z": 90.25, "COMPASS_DIA_X": 1.02,
              "COMPASS_DIA_Y": 0.98, "COMPASS_DIA_Z": 1.1, "COMPASS_ODI_X": -0.01, "COMPASS_ODI_Y": 0.007,
              "COMPASS_ODI_Z": 0.014, "COMPASS_SCALE": 1.1,
              "COMPASS_OFS2_X": 10.0, "COMPASS_OFS2_Y": 20.0, "COMPASS_OFS2_Z": -30.0}
    path, logged = write_dataflash(tmp_path / "known.log", {0: raw, 1: raw * 0.5}, params)
    assert detect_format(path) == "dataflash"  # by content: the extension is not .bin
    rec = read_quiet(path)
    f32 = lambda v: float(np.float32(v))  # noqa: E731 -- PARM values are logged as float32
    mat = np.array([[1.02, -0.01, 0.007], [-0.01, 0.98, 0.014], [0.007, 0.014, 1.1]], dtype=np.float32)
    expected = np.linalg.solve(mat.astype(float), logged[0].T).T / f32(1.1) - [-58.5, 57.125, 90.25]
    np.testing.assert_allclose(rec.mag, expected, rtol=1e-12, atol=1e-9)
    assert np.max(np.abs(rec.mag - raw)) < 1.5  # only the 1-mGauss int16 quantisation of the log remains
    rec1 = read_quiet(path, instance=1)
    np.testing.assert_allclose(rec1.mag, logged[1] - [10.0, 20.0, -30.0], atol=1e-9)
    np.testing.assert_allclose(rec.t_s, np.arange(40) * 0.02, atol=1e-9)
    np.testing.assert_allclose(rec.accel_mps2[:, 0], 2.0 + np.arange(40) * 0.02, atol=1e-6)  # interpolated
    assert rec.gps.lon_deg == pytest.approx(149.1653034)


def test_scale_outside_range_is_not_applied(tmp_path):
    raw = np.tile([100.0, 200.0, -300.0], (5, 1))
    params = {"COMPASS_OFS_X": 5.0, "COMPASS_OFS_Y": 0.0, "COMPASS_OFS_Z": 0.0, "COMPASS_SCALE": 2.0}
    path, logged = write_dataflash(tmp_path / "s.bin", {0: raw}, params)
    np.testing.assert_allclose(read_quiet(path).mag, logged[0] - [5.0, 0, 0], atol=1e-9)


def test_motor_offsets_are_removed(tmp_path):
    raw = np.tile([100.0, 200.0, -300.0], (5, 1))
    params = {"COMPASS_OFS_X": 0.0, "COMPASS_OFS_Y": 0.0, "COMPASS_OFS_Z": 0.0}
    path, logged = write_dataflash(tmp_path / "m.bin", {0: raw}, params, mot=(7, -3, 2))
    np.testing.assert_allclose(read_quiet(path).mag, logged[0] - [7, -3, 2], atol=1e-9)


def test_log_without_mag(tmp_path):
    w = DataFlashWriter()
    w.define("PARM", "QNf", ["TimeUS", "Name", "Value"])
    w.write("PARM", 1, "FORMAT_VERSION", 13.0)
    path = w.save(tmp_path / "nomag.bin")
    with pytest.raises(LogFormatError, match=r"nomag.bin: DataFlash log has no MAG messages \(found: .*PARM"):
        read_quiet(path)


def test_missing_instance():
    with pytest.raises(LogFormatError, match="instance 5 .*instances present: 0, 1, 2"):
        read_quiet(sample(), instance=5)


@pytest.mark.parametrize("size", [2, 3, 50, 1000])
def test_truncated_real_log(tmp_path, size):
    path = tmp_path / "cut.bin"
    path.write_bytes(sample().read_bytes()[:size])
    with pytest.raises(LogFormatError, match="cut.bin"):
        read_quiet(path)


def test_garbage_with_dataflash_head(tmp_path):
    path = tmp_path / "junk.bin"
    path.write_bytes(b"\xa3\x95" + bytes(range(256)) * 40)
    with pytest.raises(LogFormatError, match="junk.bin"):
        read_quiet(path)


def test_gps_time():
    assert gps_to_utc(1973, 6448000) == np.datetime64("2017-10-29T01:47:10", "ms")
    assert gps_to_utc(1800, 0) == np.datetime64("2014-07-05T23:59:44", "ms")  # 16 leap seconds in 2014


def test_truncated_log_warns_and_is_marked(tmp_path):
    data = sample().read_bytes()
    path = tmp_path / "half.bin"
    path.write_bytes(data[:len(data) // 2])
    with pytest.warns(UserWarning, match=r"half.bin: the log is truncated: it ends with \d+ bytes at byte \d+ of "
                                         rf"{len(data) // 2} that are not a complete message \(an incomplete [A-Z0-9]+ message "
                                         r"of \d+ bytes\), after \d+\.\d\d s of MAG data"):
        rec = read_recording(path)
    assert rec.metadata["truncated"] is True and len(rec) >= 1
    at = rec.metadata["truncated_at_byte"]
    assert 0 < at < len(data) // 2
    # cut on that message's boundary, or complete: not flagged
    boundary = tmp_path / "boundary.bin"
    boundary.write_bytes(data[:at])
    assert read_quiet(boundary).metadata["truncated"] is False
    # the pymavlink sample itself is exactly 64 KiB, cut inside its last (AHR2) message: it says so
    with pytest.warns(UserWarning, match=r"truncated: it ends with 24 bytes at byte 65512 of 65536 that are not a "
                                         r"complete message \(an incomplete AHR2 message of 45 bytes\)"):
        assert read_recording(sample()).metadata["truncated"] is True


def test_written_log_cut_inside_the_last_message(tmp_path):
    raw = np.tile([150.0, -80.0, 420.0], (40, 1))
    path, _ = write_dataflash(tmp_path / "w.bin", {0: raw}, {"COMPASS_OFS_X": 1.0, "COMPASS_OFS_Y": 2.0,
                                                            "COMPASS_OFS_Z": 3.0})
    data = path.read_bytes()
    assert read_quiet(path).metadata["truncated"] is False
    for drop in (1, 5):
        short = tmp_path / f"w{drop}.bin"
        short.write_bytes(data[:-drop])
        with pytest.warns(UserWarning, match="truncated"):
            rec = read_recording(short)
        assert rec.metadata["truncated"] is True and rec.metadata["truncated_at_byte"] < len(data) - drop
    tail = tmp_path / "tail.bin"      # a stray header byte after the last message
    tail.write_bytes(data + b"\xa3")
    with pytest.warns(UserWarning, match=r"ends with 1 bytes"):
        assert read_recording(tail).metadata["truncated"] is True


@pytest.mark.parametrize("name, layout", [("dronekit_la_log171.bin", "TimeMS, MOfsX (ArduCopter 3.3)"),
                                          ("arduplane_423_center_0003.bin", "MAG with I, MOX (ArduPlane 4.2)")])
def test_old_and_new_message_layouts_are_read(name, layout):
    """Both DataFlash layouts of the MAG/IMU messages: time stamps in ms or us, motor offsets MOfs* or MO*."""
    rec = read_recording(shared_data(f"logs/{name}"))
    assert len(rec) > 100, layout
    dt = np.diff(rec.t_s)
    assert np.all(np.isfinite(rec.mag)) and np.all(dt >= 0) and 0.005 < np.median(dt) < 0.5, layout


def test_old_layout_gps_fix_keeps_its_date():
    """ArduCopter 3.3's GPS message (Week, TimeMS: GPS week and ms of week, T: boot ms) dates the first fix as the
    modern GWk/GMS does: the fix's time is the GPS time of the first 3D fix, consistent with the log's UTC at boot
    time 0 (the DroneKit log was flown in November 2015, 17 leap seconds)."""
    from compasscal.io import read_log

    log = read_log(shared_data("logs/dronekit_la_log171.bin"))
    fix = log.gps
    assert fix is not None and fix.time is not None
    first = log.utc_at_zero + np.timedelta64(int(round(float(log.position.t_s[0]) * 1e3)), "ms")
    assert abs(fix.time - first) <= np.timedelta64(1, "ms")
    assert str(fix.time.astype("datetime64[M]")) == "2015-11"
    assert read_recording(shared_data("logs/dronekit_la_log171.bin")).gps.time == fix.time
