"""Fixtures for the live tests: a LiveSession on a replayed simulation, served on a free port in a thread."""

from __future__ import annotations

import pytest

from compasscal.live import LiveOptions, LiveSession
from compasscal.live.sources import ReplaySource
from _support.live_server import serve, sphere_recording


@pytest.fixture
def replay_factory():
    """make(recording, speed, **options) -> LiveSession replaying the recording."""
    def make(rec, speed: float = 60.0, **options) -> LiveSession:
        return LiveSession(lambda sink: ReplaySource(sink, rec, speed), LiveOptions(**options))
    return make


@pytest.fixture
def served_replay(replay_factory, tmp_path):
    """A full-sphere simulation (1500 samples, 120 s) replayed at x80 (1.5 s), saving to tmp_path/cal.json."""
    session = replay_factory(sphere_recording(), 80.0, output=str(tmp_path / "cal.json"))
    yield from serve(session)
