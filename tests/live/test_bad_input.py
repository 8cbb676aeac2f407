"""Bad input to ``compasscal live`` (issue 22): buffer bounds, an output folder that does not exist, and the Host
check against DNS rebinding (a real request to a real server: the header is what a browser sends)."""

from __future__ import annotations

import http.client
import json
from urllib.parse import urlsplit

import pytest

from compasscal.cli.main import main
from compasscal.live.buffer import MAX_CAPACITY, MIN_CAPACITY, ThinnedBuffer
from compasscal.live.server import allowed_host, host_name

from _support.live_server import TOKEN, serve, sphere_recording


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("size", ["0", "-5", str(MIN_CAPACITY - 1), str(MAX_CAPACITY + 1), "1000000000"])
def test_buffer_out_of_range_is_one_line(size, capsys):
    assert main(["live", "--source", "stdin", "--no-browser", "--port", "0", "--buffer", size]) == 2
    line = one_error_line(capsys)
    assert f"--buffer {size}" in line and f"{MIN_CAPACITY}-{MAX_CAPACITY}" in line


def test_buffer_bounds_are_the_api_bounds():
    ThinnedBuffer(MIN_CAPACITY)
    ThinnedBuffer(MAX_CAPACITY)
    for bad in (MIN_CAPACITY - 1, MAX_CAPACITY + 1):
        with pytest.raises(ValueError, match="holds"):
            ThinnedBuffer(bad)


def test_output_in_a_missing_folder_is_refused_at_start(tmp_path, capsys):
    target = tmp_path / "missing" / "c.json"
    assert main(["live", "--source", "stdin", "--no-browser", "--port", "0", "-o", str(target)]) == 2
    assert "does not exist" in one_error_line(capsys)


@pytest.mark.parametrize("header,name", [("127.0.0.1:8765", "127.0.0.1"), ("[::1]:80", "::1"),
                                         ("LocalHost", "localhost"), ("evil.example:8765", "evil.example"),
                                         ("::1", "::1")])
def test_host_name(header, name):
    assert host_name(header) == name


def test_allowed_hosts():
    assert allowed_host("127.0.0.1", "127.0.0.1") and allowed_host("localhost", "127.0.0.1")
    assert allowed_host("app.localhost", "127.0.0.1") and allowed_host("10.1.2.3", "0.0.0.0")
    assert not allowed_host("evil.example", "127.0.0.1")
    assert not allowed_host("localhost.evil.example", "127.0.0.1")
    assert not allowed_host("", "127.0.0.1")
    assert allowed_host("rig.lab", "0.0.0.0", ("rig.lab",)) and not allowed_host("rog.lab", "0.0.0.0", ("rig.lab",))


@pytest.fixture
def served(replay_factory, tmp_path):
    yield from serve(replay_factory(sphere_recording(300), 80.0, output=str(tmp_path / "cal.json")))


def request(url: str, path: str, host: str | None) -> tuple[int, dict]:
    parts = urlsplit(url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=10)
    try:
        conn.putrequest("GET", path, skip_host=True)
        if host is not None:
            conn.putheader("Host", host)
        conn.endheaders()
        res = conn.getresponse()
        return res.status, json.loads(res.read() or b"{}")
    finally:
        conn.close()


def test_foreign_host_refused_before_the_token(served):
    port = urlsplit(served.url).port
    status, body = request(served.url, f"/api/state?token={TOKEN}", f"evil.example:{port}")
    assert status == 421 and "DNS rebinding" in body["error"]
    status, _ = request(served.url, "/api/state", f"evil.example:{port}")  # no token: still the Host answer
    assert status == 421
    for ok_host in (f"127.0.0.1:{port}", f"localhost:{port}"):
        status, body = request(served.url, f"/api/state?token={TOKEN}", ok_host)
        assert status == 200 and "state" in body
    assert request(served.url, "/api/state", f"localhost:{port}")[0] == 401  # the token check still follows
