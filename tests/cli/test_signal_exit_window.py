"""A SIGTERM or Ctrl-C that arrives once the output is in place (issue 22): the run is never reported as killed or
as having left nothing, and never prints a traceback. Real subprocesses; the hook COMPASSCAL_TEST_PAUSE_AFTER_RENAME_S
(compasscal.core.atomic) holds the process right after the rename, so the signal lands in that window every time."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from compasscal.core.atomic import PAUSE_ENV
from compasscal.cli.main import EXIT_INTERRUPTED, EXIT_TERMINATED
from _support.pipeline_helpers import simulated_calibration
from _support.pipeline_helpers import simulated_calibration

ENTRY = [sys.executable, "-m", "compasscal.cli.main"]
CODE = {signal.SIGTERM: EXIT_TERMINATED, signal.SIGINT: EXIT_INTERRUPTED}


@pytest.fixture(scope="module")
def cal(tmp_path_factory):
    return simulated_calibration(tmp_path_factory.mktemp("exitwindow"), seed=2)[1]


def run_and_signal(cal, out, signum, pause_s: float | None, after_s: float = 0.0):
    """Start ``export``; once ``out`` exists wait ``after_s`` and send ``signum``; (returncode, stderr)."""
    env = dict(os.environ)
    if pause_s is not None:
        env[PAUSE_ENV] = str(pause_s)
    proc = subprocess.Popen(ENTRY + ["export", str(cal), "--format", "json", "-o", str(out)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.001)
    time.sleep(after_s)
    if proc.poll() is None:
        proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert out.exists()
    json.loads(out.read_text())  # complete
    return proc.returncode, err


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_right_after_the_rename_says_the_output_was_written(cal, tmp_path, signum):
    for attempt in range(3):
        out = tmp_path / f"out{attempt}.json"
        code, err = run_and_signal(cal, out, signum, pause_s=2.0)
        assert code == CODE[signum], (code, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and f"after writing {out} (complete)" in lines[0], err


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_in_the_exit_window_never_kills_or_lies(cal, tmp_path, signum):
    """No hook: the signal lands somewhere between the rename and the process's end (interpreter shut-down
    included): exit 0, or the code of the signal with the line naming the written file; never death by the
    signal, never "no partial output was left", never a traceback."""
    for attempt, after_s in enumerate((0.0, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05)):
        out = tmp_path / f"out{attempt}.json"
        code, err = run_and_signal(cal, out, signum, pause_s=None, after_s=after_s)
        assert code in (0, CODE[signum]), (after_s, code, err)
        assert "Traceback" not in err and "Exception ignored" not in err, err
        if code:
            assert "after writing" in err and "no partial output" not in err, err
