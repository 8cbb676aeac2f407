"""``compasscal live`` as a user runs it: the URL with its token, port in use, Ctrl-C, --host warning."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

from compasscal.cli.live import status_line
from compasscal.simulation import simulate
from compasscal.io import write_table

CLI = [sys.executable, "-m", "compasscal.cli.main", "live"]


@pytest.fixture
def recording_csv(tmp_path):
    rec = simulate(600, motion="sphere", seed=4).recording
    path = tmp_path / "rec.csv"
    write_table(path, {"t": rec.t_s, "mx_uT": rec.mag[:, 0], "my_uT": rec.mag[:, 1], "mz_uT": rec.mag[:, 2],
                       "ax": rec.accel_mps2[:, 0], "ay": rec.accel_mps2[:, 1], "az": rec.accel_mps2[:, 2]})
    return path


def start(args, **kw):
    return subprocess.Popen(CLI + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, **kw)


def url_of(proc) -> str:
    line = proc.stdout.readline()
    assert line.startswith("compasscal live: http://"), line
    return line.split(": ", 1)[1].strip()


def test_url_with_random_token_then_ctrl_c_stops_within_two_seconds(recording_csv, tmp_path):
    proc = start(["--source", f"replay:{recording_csv}", "--speed", "100", "--port", "0", "--no-browser",
                  "-o", str(tmp_path / "cal.json")])
    try:
        url = url_of(proc)
        token = url.split("token=")[1]
        assert len(token) >= 16
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            state = json.load(urllib.request.urlopen(url.replace("/?", "/api/state?"), timeout=5))
            if state["source"]["finished"] and state["state"] == "good":
                break
            time.sleep(0.2)
        assert state["state"] == "good"
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=5)
        assert time.monotonic() - t0 < 2.0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0 and "stopped" in err and "Traceback" not in err
    assert "good" in out  # the --no-browser status lines


def test_port_in_use_is_a_one_line_error(recording_csv):
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen(1)
    port = taken.getsockname()[1]
    try:
        proc = start(["--source", f"replay:{recording_csv}", "--port", str(port), "--no-browser"])
        out, err = proc.communicate(timeout=20)
    finally:
        taken.close()
    assert proc.returncode == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"port {port}" in lines[0] and "in use" in lines[0], err


def test_missing_replay_file_is_named_before_the_port(tmp_path):
    """The source is checked before the port: a missing file is the error, even where the port is taken."""
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen(1)
    missing = tmp_path / "nonexistent.csv"
    try:
        proc = start(["--source", f"replay:{missing}", "--port", str(taken.getsockname()[1]), "--no-browser"])
        _, err = proc.communicate(timeout=20)
    finally:
        taken.close()
    lines = err.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, err
    assert "nonexistent.csv" in lines[0] and "in use" not in lines[0], err


def test_bad_source_and_other_host_warning(recording_csv):
    proc = start(["--source", "tcp:1.2.3.4:5", "--no-browser"])
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 2 and "unknown kind 'tcp'" in err and len(err.strip().splitlines()) == 1
    proc = start(["--source", f"replay:{recording_csv}", "--host", "0.0.0.0", "--port", "0", "--no-browser",
                  "--token", "abc"])
    try:
        assert url_of(proc).endswith("/?token=abc")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "warning: listening on 0.0.0.0" in err


def test_status_line_names_state_coverage_and_source_trouble():
    state = {"state": "collecting", "samples": 1234, "samples_kept": 400, "input_rate_hz": 99.6,
             "coverage_pct": 41.0, "model": None, "predicted_heading_error_deg": None,
             "verdict": "keep turning: nose down missing",
             "source": {"silent": True, "connected": True, "status": "udp 127.0.0.1:9000: no data for 5 s",
                        "malformed_lines": 3}}
    line = status_line(state)
    for part in ("collecting", "1234 samples", "coverage 41%", "nose down missing", "no data for 5 s",
                 "3 malformed"):
        assert part in line
