"""Where live samples come from: a serial port, UDP, stdin, MAVLink, or a recording replayed at real time x speed.

A source runs in its own thread and hands batches of samples (``lines.Samples``) to a ``sink``; it never stops on
bad data (text lines it cannot read are counted by its ``LineParser``) and survives a link that goes away: a serial
port that is unplugged is reopened every ``RETRY_S``, and silence on any source is shown as such until data return.
Every blocking call has a short timeout so that ``stop()`` ends the thread within a fraction of a second.
"""

from __future__ import annotations

import os
import select
import socket
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..core.errors import InputError
from ..io import read_recording
from .lines import LineParser, Samples, empty_samples
from .mavlink import MAVLINK_MESSAGES, ImuSelector

#: a source that delivered nothing for this long is shown as silent ("no data for N s")
SILENCE_S = 2.0
#: a lost serial port or MAVLink link is reopened this often
RETRY_S = 1.0
#: every blocking read returns after this long, so a stop request is seen quickly
POLL_S = 0.1
#: a replay hands over the samples that are due this often
REPLAY_TICK_S = 0.02
#: the sample rate a replayed recording without time stamps is played at
REPLAY_DEFAULT_RATE_HZ = 100.0

SOURCE_KINDS = ("serial", "udp", "stdin", "mavlink", "replay")

Sink = Callable[[Samples], None]


@dataclass(frozen=True)
class SourceSpec:
    """A parsed ``--source``: kind and its argument (device, host:port, MAVLink connection string, file)."""

    kind: str
    target: str


def parse_source(text: str) -> SourceSpec:
    """``serial:/dev/ttyUSB0``, ``udp:127.0.0.1:9000``, ``stdin``, ``mavlink:udpin:127.0.0.1:14550``,
    ``replay:FILE``."""
    kind, _, target = text.partition(":")
    if kind not in SOURCE_KINDS:
        raise InputError(f"--source {text!r}: unknown kind {kind!r}; use serial:DEVICE, udp:HOST:PORT, stdin, "
                         "mavlink:CONNECTION or replay:FILE")
    if kind == "stdin":
        if target:
            raise InputError(f"--source {text!r}: stdin takes no argument")
    elif not target:
        raise InputError(f"--source {kind}: needs an argument, e.g. " + {
            "serial": "serial:/dev/ttyUSB0", "udp": "udp:127.0.0.1:9000", "mavlink": "mavlink:udpin:127.0.0.1:14550",
            "replay": "replay:recording.csv"}[kind])
    if kind == "udp":
        _host_port(target, text)
    return SourceSpec(kind, target)


def _host_port(target: str, text: str) -> tuple[str, int]:
    host, _, port = target.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not host or not 0 < number < 65536:
        raise InputError(f"--source {text!r}: expected udp:HOST:PORT, e.g. udp:127.0.0.1:9000")
    return host.strip("[]"), number


class Source:
    """Base class: a thread that calls ``sink`` with sample batches and keeps ``status`` up to date."""

    kind = "source"

    def __init__(self, sink: Sink, parser: LineParser | None = None) -> None:
        self.sink = sink
        self.parser = parser or LineParser()
        self.status = "starting"
        self.connected = False
        self.finished = False  # a replay or stdin that reached its end
        self.samples = 0
        self.last_data = time.monotonic()
        self.notes: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._guarded, name=f"compasscal-live-{self.kind}", daemon=True)

    # -------------------------------------------------------------------------------------------------- lifecycle
    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    @property
    def units(self) -> str:
        return self.parser.units

    @property
    def units_source(self) -> str:
        return self.parser.units_source

    @property
    def metadata(self) -> dict:
        """Recording metadata for the refit (a replay: its file's)."""
        return {}

    def seconds(self, t: np.ndarray | None) -> np.ndarray | None:
        """The stream's time column (``Samples.t_s`` of every row kept) in seconds: as it came (a replay's are)."""
        return t

    def _guarded(self) -> None:
        try:
            self.run()
        except Exception as err:  # a source must never take the server down; say what happened
            self.connected = False
            self.status = f"stopped: {err.__class__.__name__}: {err}"

    def run(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    # -------------------------------------------------------------------------------------------------- helpers
    def emit(self, batch: Samples) -> None:
        if len(batch):
            self.samples += len(batch)
            self.last_data = time.monotonic()
            self.sink(batch)

    def _alive(self, what: str) -> None:
        """Status after a read: streaming, or silent for a while (the link may be gone; it recovers by itself)."""
        quiet = time.monotonic() - self.last_data
        self.status = f"{what}: streaming" if quiet < SILENCE_S else f"{what}: no data for {quiet:.0f} s"

    @property
    def silent(self) -> bool:
        return not self.finished and time.monotonic() - self.last_data >= SILENCE_S


class _LineSource(Source):
    """Text sources: bytes arrive in chunks, complete lines are parsed, a partial line waits for its end."""

    def __init__(self, sink: Sink, parser: LineParser | None = None) -> None:
        super().__init__(sink, parser)
        self._carry = b""

    def seconds(self, t: np.ndarray | None) -> np.ndarray | None:
        """The lines' time column in seconds, as a file's is read (``LineParser.seconds``)."""
        return self.parser.seconds(t)

    def feed(self, data: bytes, final: bool = False) -> None:
        data = self._carry + data
        lines = data.split(b"\n")
        self._carry = b"" if final else lines.pop()
        if len(self._carry) > 65536:  # a stream without line ends is not text: count it, do not grow forever
            self.parser._bad(self._carry[:80].decode("ascii", "replace"))
            self._carry = b""
        text = [ln.decode("utf-8", "replace").rstrip("\r") for ln in lines]
        self.emit(self.parser.parse(text))


class SerialSource(_LineSource):
    kind = "serial"

    def __init__(self, sink: Sink, device: str, baud: int = 115200, parser: LineParser | None = None) -> None:
        super().__init__(sink, parser)
        self.device = device
        self.baud = baud

    def run(self) -> None:
        import serial  # pyserial

        while not self._stop.is_set():
            try:
                port = serial.Serial(self.device, self.baud, timeout=POLL_S)
            except (serial.SerialException, OSError, ValueError) as err:
                self.connected = False
                self.status = f"serial {self.device}: cannot open ({_reason(err)}); retrying every {RETRY_S:g} s"
                self._stop.wait(RETRY_S)
                continue
            self.connected = True
            self.last_data = time.monotonic()
            try:
                while not self._stop.is_set():
                    data = port.read(max(1, port.in_waiting))
                    if data:
                        self.feed(data)
                    self._alive(f"serial {self.device} at {self.baud} baud")
            except (serial.SerialException, OSError) as err:
                self.connected = False
                self.status = f"serial {self.device}: disconnected ({_reason(err)}); retrying every {RETRY_S:g} s"
                self._carry = b""
            finally:
                port.close()
            self._stop.wait(RETRY_S)


class UdpSource(_LineSource):
    kind = "udp"

    def __init__(self, sink: Sink, target: str, parser: LineParser | None = None) -> None:
        super().__init__(sink, parser)
        self.host, self.port = _host_port(target, f"udp:{target}")
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self.sock.bind((self.host, self.port))
        except OSError as err:
            self.sock.close()
            raise InputError(f"--source udp:{target}: cannot listen there ({_reason(err)}); pick another port") \
                from None
        self.sock.settimeout(POLL_S)

    def run(self) -> None:
        self.connected = True
        self.last_data = time.monotonic() - SILENCE_S  # nothing arrived yet
        try:
            while not self._stop.is_set():
                try:
                    data = self.sock.recv(65536)
                except socket.timeout:
                    data = b""
                if data:
                    # one datagram is one or more whole lines
                    self.feed(data if data.endswith(b"\n") else data + b"\n")
                self._alive(f"udp {self.host}:{self.port}")
        finally:
            self.sock.close()


class StdinSource(_LineSource):
    kind = "stdin"

    def __init__(self, sink: Sink, parser: LineParser | None = None, stream=None) -> None:
        super().__init__(sink, parser)
        self.stream = stream if stream is not None else sys.stdin.buffer

    def run(self) -> None:
        self.connected = True
        fd = self.stream.fileno()
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], POLL_S)
            if ready:
                data = os.read(fd, 65536)
                if not data:
                    self.feed(b"", final=True)
                    self.finished, self.connected = True, False
                    self.status = "stdin: ended (end of input)"
                    return
                self.feed(data)
            self._alive("stdin")


class MavlinkSource(Source):
    """RAW_IMU / SCALED_IMU / SCALED_IMU2 / SCALED_IMU3 / HIGHRES_IMU from a pymavlink connection.

    The first of these message types to arrive (for ``instance``) is used, so a stream that carries several does
    not mix sensors or units.
    """

    kind = "mavlink"

    def __init__(self, sink: Sink, connection: str, *, instance: int | None = None, units: str | None = None,
                 baud: int = 115200) -> None:
        super().__init__(sink, LineParser(units=units))
        self.connection = connection
        self.selector = ImuSelector(instance)
        self.baud = baud
        self._units_option = units

    @property
    def message(self) -> str | None:
        return self.selector.message

    @property
    def units(self) -> str:
        return self._units_option or self.selector.units or "mgauss"

    @property
    def units_source(self) -> str:
        return "option" if self._units_option else "header"

    def run(self) -> None:
        from pymavlink import mavutil

        while not self._stop.is_set():
            try:
                link = mavutil.mavlink_connection(self.connection, baud=self.baud, autoreconnect=True)
            except Exception as err:  # pymavlink raises many types for a bad connection string or device
                self.connected = False
                self.status = f"mavlink {self.connection}: cannot open ({_reason(err)}); retrying every {RETRY_S:g} s"
                self._stop.wait(RETRY_S)
                continue
            self.connected = True
            self.last_data = time.monotonic() - SILENCE_S
            try:
                self._read(link)
            except Exception as err:
                self.connected = False
                self.status = f"mavlink {self.connection}: disconnected ({_reason(err)}); retrying"
            finally:
                link.close()
            self._stop.wait(RETRY_S if not self._stop.is_set() else 0)

    def _read(self, link) -> None:
        types = list(MAVLINK_MESSAGES)
        while not self._stop.is_set():
            wanted = []
            deadline = time.monotonic() + REPLAY_TICK_S
            while time.monotonic() < deadline:  # gather what is waiting into one batch
                msg = link.recv_match(type=types, blocking=True, timeout=POLL_S)
                if msg is None:
                    break
                if self.selector.wanted(msg):
                    wanted.append(msg)
            if wanted:
                self.emit(Samples(*self.selector.rows(wanted), self.units))
            self._alive(f"mavlink {self.connection}" + (f" ({self.message})" if self.message else ""))


class ReplaySource(Source):
    """A recording (any format ``calibrate`` reads) played back at real time x ``speed``, in batches."""

    kind = "replay"

    def __init__(self, sink: Sink, recording, speed: float = 1.0) -> None:
        super().__init__(sink)
        if not (np.isfinite(speed) and speed > 0):
            raise InputError(f"--speed must be a positive number, not {speed}")
        self.recording = recording
        self.speed = float(speed)
        n = len(recording)
        t = recording.t_s
        # the time stamps travel with the samples as they are (calibrate's windows and lag read them), while the
        # pacing needs times that exist and never decrease
        self._t_s = None if t is None else np.asarray(t, dtype=np.float64)
        if t is None or not np.all(np.isfinite(t)) or n < 2 or np.any(np.diff(t) < 0):
            t = np.arange(n) / REPLAY_DEFAULT_RATE_HZ
        self.t_rel = t - t[0] if n else t
        nan = np.full((n, 3), np.nan)
        self._accel = recording.accel_mps2 if recording.accel_mps2 is not None else nan
        self._gyro = recording.gyro_rad_s if recording.gyro_rad_s is not None else nan

    @property
    def units(self) -> str:
        return self.recording.units

    @property
    def units_source(self) -> str:
        return self.recording.metadata.get("units_source", "header")

    @property
    def metadata(self) -> dict:
        """What the reader found out about the file (its format, time base, repeats): calibrate's cleaning reads it."""
        return dict(self.recording.metadata)

    @property
    def progress(self) -> float:
        return self.samples / max(len(self.recording), 1)

    def run(self) -> None:
        self.connected = True
        start = time.monotonic()
        done = 0
        n = len(self.recording)
        while not self._stop.is_set() and done < n:
            due = int(np.searchsorted(self.t_rel, (time.monotonic() - start) * self.speed, side="right"))
            if due > done:
                rows = slice(done, due)
                self.emit(Samples(self.recording.mag[rows], self._accel[rows], self._gyro[rows],
                                  self.recording.units, None if self._t_s is None else self._t_s[rows]))
                done = due
            self.status = f"replay {self.recording.source}: {100 * done / max(n, 1):.0f}% at x{self.speed:g}"
            self._stop.wait(REPLAY_TICK_S)
        if done >= n:
            self.finished, self.connected = True, False
            self.status = f"replay {self.recording.source}: finished ({n} samples)"


def make_source(spec: SourceSpec, sink: Sink, *, baud: int = 115200, speed: float = 1.0, units: str | None = None,
                columns: str | None = None, accel_units: str = "auto", gyro_units: str = "rad/s",
                instance: int | None = None) -> Source:
    """The source for a parsed ``--source`` with the input options (units as everywhere)."""
    def parser() -> LineParser:
        return LineParser(units=units, columns=columns, accel_units=accel_units, gyro_units=gyro_units)

    if spec.kind == "serial":
        return SerialSource(sink, spec.target, baud, parser())
    if spec.kind == "udp":
        return UdpSource(sink, spec.target, parser())
    if spec.kind == "stdin":
        return StdinSource(sink, parser())
    if spec.kind == "mavlink":
        return MavlinkSource(sink, spec.target, instance=instance, units=units, baud=baud)
    # any format calibrate reads, a ground station's .tlog included (the same message table as mavlink: streams)
    rec = read_recording(spec.target, columns=columns, units=units, accel_units=accel_units,
                         gyro_units=gyro_units, instance=instance)
    return ReplaySource(sink, rec, speed)


def _reason(err: BaseException) -> str:
    text = getattr(err, "strerror", None) or str(err) or err.__class__.__name__
    return str(text).strip().splitlines()[0][:120]


__all__ = ["SOURCE_KINDS", "SourceSpec", "parse_source", "make_source", "Source", "SerialSource", "UdpSource",
           "StdinSource", "MavlinkSource", "ReplaySource", "empty_samples"]
