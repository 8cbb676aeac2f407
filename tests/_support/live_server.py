"""Helpers for the live tests (imported by tests/live/conftest.py and the tests): a served LiveSession."""

from __future__ import annotations

import asyncio
import json
import socket
import threading
import time
import urllib.error
import urllib.request
from dataclasses import dataclass

from compasscal.live import LiveSession
from compasscal.live.server import bind, make_server
from compasscal.simulation import simulate

TOKEN = "test-token"


def free_udp_port() -> int:
    """A UDP port on loopback that nothing listens on (now)."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    return port


def sphere_recording(n: int = 1500, seed: int = 11):
    """A hand-held full rotation with accelerometer and gyro, 50 uT, 0.3 uT noise (120 s)."""
    return simulate(n, motion="sphere", noise_std=0.3, seed=seed).recording


@dataclass
class Served:
    session: LiveSession
    url: str
    token: str

    def request(self, path: str, method: str = "GET", token: str | None = TOKEN) -> tuple[int, dict]:
        sep = "&" if "?" in path else "?"
        full = self.url + path + (f"{sep}token={token}" if token is not None else "")
        req = urllib.request.Request(full, method=method, data=b"" if method == "POST" else None)
        try:
            with urllib.request.urlopen(req, timeout=10) as res:
                body = res.read()
                return res.status, json.loads(body) if res.headers.get_content_type() == "application/json" \
                    else {"text": body.decode()}
        except urllib.error.HTTPError as err:
            return err.code, json.loads(err.read() or b"{}")

    def wait_for(self, predicate, timeout: float = 15.0, what: str = "condition") -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            _, state = self.request("/api/state")
            if predicate(state):
                return state
            time.sleep(0.1)
        raise AssertionError(f"timed out waiting for {what}; last state: {state['state']} {state['verdict']}")


def serve(session: LiveSession, token: str = TOKEN):
    """Start ``session`` and its server on a free loopback port; yield a Served; stop both."""
    sock = bind("127.0.0.1", 0)
    server = make_server(session, token, sock)
    thread = threading.Thread(target=lambda: asyncio.run(server.serve(sockets=[sock])), daemon=True)
    session.start()
    thread.start()
    deadline = time.monotonic() + 10
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.02)
    port = sock.getsockname()[1]
    try:
        yield Served(session, f"http://127.0.0.1:{port}", token)
    finally:
        server.should_exit = True
        thread.join(5)
        session.stop()
        sock.close()
