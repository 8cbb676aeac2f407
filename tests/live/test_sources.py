"""Sources: serial (a pseudo-terminal), UDP, stdin, MAVLink; disconnects are shown and recovered."""

from __future__ import annotations

import os
import socket
import threading
import time

import numpy as np
import pytest

from compasscal.core.errors import InputError, LogFormatError
from compasscal.live import sources
from compasscal.live.lines import LineParser
from compasscal.live.sources import MavlinkSource, SerialSource, StdinSource, UdpSource, parse_source

from _support.live_server import free_udp_port


class Collector:
    def __init__(self):
        self.batches = []
        self.lock = threading.Lock()

    def __call__(self, batch):
        with self.lock:
            self.batches.append(batch)

    @property
    def mag(self):
        with self.lock:
            return np.vstack([b.mag for b in self.batches]) if self.batches else np.empty((0, 3))


def wait(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture
def fast_silence(monkeypatch):
    monkeypatch.setattr(sources, "SILENCE_S", 0.4)
    monkeypatch.setattr(sources, "RETRY_S", 0.2)


def test_parse_source_specs():
    assert parse_source("serial:/dev/ttyUSB0").target == "/dev/ttyUSB0"
    assert parse_source("udp:127.0.0.1:9000").kind == "udp"
    assert parse_source("mavlink:udpin:127.0.0.1:14550").target == "udpin:127.0.0.1:14550"
    assert parse_source("stdin").kind == "stdin"
    for bad in ("tcp:1.2.3.4:5", "serial", "udp:nohost", "udp:127.0.0.1:99999", "stdin:x", "replay:"):
        with pytest.raises(InputError):
            parse_source(bad)


def test_serial_reads_lines_survives_unplugging_and_recovers(fast_silence, tmp_path):
    master, slave = os.openpty()
    device = str(tmp_path / "ttyUSB-test")  # a stable name, as udev gives a re-plugged adapter
    os.symlink(os.ttyname(slave), device)
    got = Collector()
    src = SerialSource(got, device, 115200, LineParser(units="uT"))
    src.start()
    try:
        assert wait(lambda: src.connected)
        os.write(master, b"mx,my,mz\n1,2,3\n4,5")  # a partial line waits for its end
        assert wait(lambda: len(got.mag) == 1)
        os.write(master, b",6\nnot a sample\n")
        assert wait(lambda: len(got.mag) == 2) and src.parser.malformed == 1
        assert got.mag.tolist() == [[1, 2, 3], [4, 5, 6]]
        assert wait(lambda: "no data" in src.status)  # silence is shown
        os.close(master)  # unplugged: the port reports an error, the source retries
        os.close(slave)
        os.unlink(device)
        assert wait(lambda: not src.connected and ("disconnected" in src.status or "cannot open" in src.status))
        master, slave = os.openpty()  # plugged in again
        os.symlink(os.ttyname(slave), device)
        assert wait(lambda: src.connected)
        os.write(master, b"7,8,9\n")
        assert wait(lambda: len(got.mag) == 3) and got.mag[-1].tolist() == [7, 8, 9]
        assert wait(lambda: "streaming" in src.status)
    finally:
        src.stop()
        for fd in (master, slave):
            try:
                os.close(fd)
            except OSError:
                pass
    assert not src._thread.is_alive()


def test_udp_lines_silence_and_recovery(fast_silence):
    port = free_udp_port()
    got = Collector()
    src = UdpSource(got, f"127.0.0.1:{port}", LineParser(units="uT"))
    src.start()
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        out.sendto(b"1,2,3\n4,5,6\nbroken line", ("127.0.0.1", port))
        assert wait(lambda: len(got.mag) == 2 and src.parser.malformed == 1)
        assert wait(lambda: src.silent and "no data" in src.status)
        out.sendto(b"7,8,9", ("127.0.0.1", port))
        assert wait(lambda: len(got.mag) == 3 and not src.silent and "streaming" in src.status)
        with pytest.raises(InputError, match="cannot listen"):
            UdpSource(got, f"127.0.0.1:{port}")  # the port is taken
    finally:
        out.close()
        src.stop()


def test_stdin_reads_to_the_end():
    r, w = os.pipe()
    got = Collector()
    src = StdinSource(got, LineParser(units="uT"), stream=os.fdopen(r, "rb"))
    src.start()
    os.write(w, b"Raw:0,0,8192,0,0,0,100,200,300\n1,2,3\n")
    os.close(w)
    assert wait(lambda: src.finished)
    assert got.mag.tolist() == [[10, 20, 30], [1, 2, 3]] and "ended" in src.status
    src.stop()


def test_mavlink_scaled_and_highres_imu(fast_silence):
    from pymavlink import mavutil

    port = free_udp_port()
    got = Collector()
    src = MavlinkSource(got, f"udpin:127.0.0.1:{port}")
    src.start()
    assert wait(lambda: src.connected)
    out = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1)
    try:
        def send_all():
            for k in range(5):
                # SCALED_IMU: mG, mrad/s, mgauss; SCALED_IMU2 is another sensor (instance 1) and is ignored
                out.mav.scaled_imu_send(k, 0, 0, -1000, 100, 0, 0, 200 + k, -100, 400, 0)
                out.mav.scaled_imu2_send(k, 0, 0, -1000, 0, 0, 0, 999, 999, 999, 0)
        assert wait(lambda: (send_all() or True) and len(got.mag) >= 5, timeout=5)
        assert src.message == "SCALED_IMU" and src.units == "mgauss"
        np.testing.assert_allclose(got.mag[0], [200, -100, 400])
        b = got.batches[0]
        np.testing.assert_allclose(b.accel_mps2[0], [0, 0, -9.80665])
        np.testing.assert_allclose(b.gyro_rad_s[0], [0.1, 0, 0])
        assert not np.any(got.mag == 999)
    finally:
        out.close()
        src.stop()
    # HIGHRES_IMU (gauss, m/s^2, rad/s) counts only messages with a new magnetometer reading
    got = Collector()
    hi = MavlinkSource(got, f"udpin:127.0.0.1:{port}")
    accepted = [hi.selector.wanted(m) for m in (_highres(0x1C0), _highres(0x007))]
    assert accepted == [True, False] and hi.units == "gauss"


def _highres(fields_updated):
    from pymavlink.dialects.v20 import common

    return common.MAVLink_highres_imu_message(0, 0, 0, -9.8, 0, 0, 0, 0.2, 0.1, 0.4, 0, 0, 0, 20, fields_updated, 0)


def test_tlog_replay(tmp_path):
    """A ground station's .tlog (8-byte big-endian microsecond time stamp before each packet) replays like any
    recording: SCALED_IMU in mG, mrad/s, mgauss."""
    import struct

    from pymavlink.dialects.v20 import common

    from compasscal.live.mavlink import read_tlog
    from compasscal.simulation import simulate

    rec = simulate(300, motion="sphere", seed=9, duration_s=30.0).recording  # 10 Hz
    mav = common.MAVLink(None, srcSystem=1)
    path = tmp_path / "flight.tlog"
    with open(path, "wb") as f:
        for k in range(len(rec)):
            mag = np.round(rec.mag[k] * 10).astype(int)  # uT -> mgauss
            acc = np.round(rec.accel_mps2[k] / 9.80665 * 1000).astype(int)
            gyr = np.round(rec.gyro_rad_s[k] * 1000).astype(int)
            msg = common.MAVLink_scaled_imu_message(k * 100, *acc, *gyr, *mag, 0)
            f.write(struct.pack(">Q", int(1.7e15) + k * 100_000) + msg.pack(mav))
    tlog = read_tlog(path)
    assert len(tlog) == 300 and tlog.units == "mgauss" and tlog.metadata["mavlink_message"] == "SCALED_IMU"
    np.testing.assert_allclose(tlog.mag * 0.1, rec.mag, atol=0.051)  # mgauss -> uT, rounding
    np.testing.assert_allclose(np.diff(tlog.t_s), 0.1, atol=1e-6)
    got = Collector()
    src = sources.make_source(parse_source(f"replay:{path}"), got, speed=100.0)
    src.start()
    assert wait(lambda: src.finished)
    assert len(got.mag) == 300 and src.units == "mgauss"
    with pytest.raises(LogFormatError, match=r"flight.tlog: no magnetometer instance 2"):
        read_tlog(path, instance=2)
