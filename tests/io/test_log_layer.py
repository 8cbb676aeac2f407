"""The neutral log: real values from the shared logs, the compass identity, MAVLink 1 and 2, flight CSV cleaning."""

from __future__ import annotations

import socket
import struct
import time
import warnings

import numpy as np
import pytest

from _support.shared_data import shared_data

from compasscal.core.errors import InputError
from compasscal.io import read_log
from compasscal.io.dataflash import _suffix
from compasscal.io.log import Firmware, LogFormat


def logged_mag(path, instance):
    """MagX..Z, OfsX..Z as logged (pymavlink read directly)."""
    from pymavlink import DFReader

    log = DFReader.DFReader_binary(str(path), zero_time_base=False)
    rows = []
    while (m := log.recv_match(type=["MAG", "MAG2", "MAG3"])) is not None:
        inst = getattr(m, "I", None)
        inst = (int(m.get_type()[3:]) - 1 if len(m.get_type()) > 3 else 0) if inst is None else int(inst)
        if inst == instance:
            t = getattr(m, "TimeUS", None)
            rows.append((float(t) if t is not None else 1000.0 * m.TimeMS, m.MagX, m.MagY, m.MagZ))
    rows = np.asarray(rows)
    return rows[np.argsort(rows[:, 0], kind="stable"), 1:]


@pytest.mark.parametrize("name, instances", [("dronekit_la_log171.bin", (0, 1, 2)),
                                             ("arduplane_423_center_0003.bin", (0,))])
def test_dataflash_undone_then_recorrected_is_the_logged_field(name, instances):
    path = shared_data(f"logs/{name}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = read_log(path)
    assert log.format is LogFormat.DATAFLASH and log.firmware is Firmware.ARDUPILOT
    for inst in instances:
        s = log.stream(inst)
        p = s.onboard["parameters"]
        sfx = _suffix(s.onboard["parameter_slot"])
        vec = lambda stem, d: np.array([p.get(f"COMPASS_{stem}{sfx}_{a}", d) for a in "XYZ"])  # noqa: E731
        dia, odi, ofs = vec("DIA", 1.0), vec("ODI", 0.0), vec("OFS", 0.0)
        dia = np.ones(3) if np.all(dia == 0) else dia
        mat = np.array([[dia[0], odi[0], odi[1]], [odi[0], dia[1], odi[2]], [odi[1], odi[2], dia[2]]])
        scale = p.get(f"COMPASS_SCALE{sfx}", 0.0)
        scale = scale if 0.85 <= scale <= 1.4 else 1.0
        again = ((s.field + ofs) * scale) @ mat.T  # AP_Compass_Backend::correct_field, no motor term logged here
        logged = logged_mag(path, inst)
        # int16 mGauss in the log: the re-corrected field is within the 1 mGauss quantisation of the logged one
        assert np.max(np.abs(again - logged)) <= 1.0 + 1e-6
        assert s.quantisation_mgauss == 1.0


def test_device_ids_are_the_logged_parameters():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        old = read_log(shared_data("logs/dronekit_la_log171.bin"))
        new = read_log(shared_data("logs/arduplane_423_center_0003.bin"))
    # before 4.1: COMPASS_DEV_ID, DEV_ID2, DEV_ID3 by instance
    assert [old.identity(i).device_id for i in (0, 1, 2)] == [int(old.parameters[f"COMPASS_DEV_ID{s}"])
                                                              for s in ("", "2", "3")] == [73225, 131874, 66826]
    # 4.1 and later: MAG instance 0 is priority 1, COMPASS_PRIO1_ID
    assert new.identity(0).device_id == int(new.parameters["COMPASS_PRIO1_ID"]) == 855297
    rec = new.recording(0, warn=False)
    assert (rec.metadata["format"], rec.metadata["instance"], rec.metadata["device_id"],
            rec.metadata["autopilot"]) == ("dataflash", 0, 855297, "ardupilot")


def test_px4_sample_magnetometer_from_sensor_combined():
    from compasscal.flight.inputs import flight_view

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = read_log(shared_data("logs/px4_sample.ulg"))
    s = log.stream(0)
    assert s.topic == "sensor_combined" and s.residual_mode and s.units == "gauss"
    assert 0.3 < np.median(np.linalg.norm(s.field, axis=1)) < 0.7      # the Earth's field in gauss
    flight = flight_view(log)
    assert flight.mags[0].topic == "sensor_combined" and flight.attitude_source == "vehicle_attitude"


def test_mavlink1_raw_imu_is_instance_0():
    """pymavlink's MAVLink 1 RAW_IMU has no id field; msg.id is the message id 27."""
    from pymavlink import mavutil

    from compasscal.io.tlog import ImuSelector

    path = shared_data("logs/arduplane_sitl_vtol.tlog")
    conn = mavutil.mavlink_connection(str(path))
    sel, n = ImuSelector(0), 0
    while (m := conn.recv_match(type=["RAW_IMU"], blocking=False)) is not None:
        n += sel.wanted(m)
    assert n == 795 and sel.message == "RAW_IMU"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = read_log(path)
    assert log.format is LogFormat.TLOG and log.firmware is Firmware.ARDUPILOT
    assert [s.topic for s in log.streams] == ["RAW_IMU", "SCALED_IMU2"]
    assert log.identity(0).device_id == int(log.parameters["COMPASS_DEV_ID"])
    assert log.identity(1).device_id == int(log.parameters["COMPASS_DEV_ID2"])


def _raw_imu_v2(link, mav2, k, inst):
    return mav2.MAVLink_raw_imu_message(k * 1000, 10, 20, -1000, 1, 2, 3, 100 + inst, 200, -300, inst, 0).pack(link)


def test_mavlink2_raw_imu_id_and_a_udp_stream_on_loopback():
    from pymavlink.dialects.v20 import ardupilotmega as mav2

    from compasscal.live.sources import make_source, parse_source

    link = mav2.MAVLink(None, srcSystem=1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    got = []
    src = make_source(parse_source(f"mavlink:udpin:127.0.0.1:{port}"), lambda b: got.append(b), instance=1)
    src.start()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            deadline = time.monotonic() + 20
            k = 0
            while sum(len(b) for b in got) < 20 and time.monotonic() < deadline:
                for inst in (0, 1):
                    tx.sendto(_raw_imu_v2(link, mav2, k, inst), ("127.0.0.1", port))
                k += 1
                time.sleep(0.01)
    finally:
        src.stop(2.0)
    mags = np.concatenate([b.mag for b in got])
    assert mags.shape[0] >= 20 and np.all(mags[:, 0] == 101)   # only id 1's messages
    assert src.message == "RAW_IMU" and src.units == "mgauss"


def test_mavlink2_tlog_instances(tmp_path):
    from pymavlink.dialects.v20 import ardupilotmega as mav2

    link = mav2.MAVLink(None, srcSystem=1)
    path = tmp_path / "two.tlog"
    with open(path, "wb") as f:
        for k in range(50):
            for inst in (0, 1):
                f.write(struct.pack(">Q", int(1.75e15) + k * 1000) + _raw_imu_v2(link, mav2, k, inst))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = read_log(path)
    assert log.instances == [0, 1]
    assert np.all(log.stream(1).field[:, 0] == 101) and np.all(log.stream(0).field[:, 0] == 100)


def _flight_csv(path, q, t=None):
    n = q.shape[0]
    t = np.arange(n) * 0.1 if t is None else t
    lines = ["t,mx_uT,my_uT,mz_uT,qw,qx,qy,qz,lat,lon"]
    lines += [f"{t[i]},{20 + i % 7},{-5 + i % 3},{40},{q[i, 0]},{q[i, 1]},{q[i, 2]},{q[i, 3]},47.4,8.5"
              for i in range(n)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _level_turn(n):
    from scipy.spatial.transform import Rotation

    yaw = np.linspace(0, 4 * np.pi, n)
    return Rotation.from_euler("ZYX", np.column_stack([yaw, 0.05 * np.sin(yaw), 0.1 * np.cos(yaw)])) \
        .as_quat(scalar_first=True)


def test_flight_csv_drops_bad_attitude_rows_and_counts_them(tmp_path):
    from compasscal.flight import read_flight

    q = _level_turn(200)
    q[10] = np.nan
    q[20] = 0.0
    t = np.arange(200) * 0.1
    t[31] = t[30]                       # a repeated time stamp
    with pytest.warns(UserWarning, match=r"3 attitude rows dropped \(2 with a NaN, zero or non-unit quaternion, "
                                         r"1 repeating a time stamp\)"):
        log = read_flight(_flight_csv(tmp_path / "f.csv", q, t))
    assert log.attitude_t_s.size == 197 and np.all(np.diff(log.attitude_t_s) > 0)


def test_flight_csv_scalar_last_quaternion_is_recognised(tmp_path):
    from compasscal.flight import read_flight

    q = _level_turn(200)
    good = read_flight(_flight_csv(tmp_path / "good.csv", q))
    with pytest.warns(UserWarning, match="x,y,z,w order"):
        swapped = read_flight(_flight_csv(tmp_path / "xyzw.csv", q[:, [1, 2, 3, 0]]))
    assert np.allclose((good.attitude * swapped.attitude.inv()).magnitude(), 0, atol=1e-9)
    assert "x,y,z,w" in swapped.attitude_source


def test_flight_csv_without_usable_attitude_is_one_line(tmp_path):
    from compasscal.flight import read_flight

    q = np.zeros((50, 4))
    with pytest.raises(InputError, match="fewer than two usable attitude rows"):
        read_flight(_flight_csv(tmp_path / "zero.csv", q))
