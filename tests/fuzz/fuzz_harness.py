"""Run one fuzz case through ``compasscal.cli.main.main`` in-process and check the promises of the command line.

A case is an argv, a folder, the input files it reads and the output paths it may write. The properties:

* the exit code is 0, 2 or 3, and no exception escapes ``main``;
* it ends within the time limit (a SIGALRM timer raises ``CaseTimeout`` where the program is);
* nothing appears at an output path unless the exit code is 0;
* no temporary file is left in the folder (``compasscal.core.atomic``'s named temporaries or any ``*.tmp``);
* no input file changes;
* stdout holds only the command's output: nothing on a failure, nothing from libraries, no traceback; a failure
  is one ``error:`` line on stderr.

Used by tests/fuzz (small derandomised budget) and benchmarks/bench_fuzz.py (the long run).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import signal
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from compasscal.cli.main import main

OK_CODES = (0, 2, 3)


class CaseTimeout(BaseException):
    """The case ran past its time limit (a hang, as far as the user can tell)."""


@dataclass
class Outcome:
    code: int | None
    seconds: float
    stdout: str
    stderr: str
    exception: str | None = None
    violations: list[str] = field(default_factory=list)

    @property
    def kind(self) -> str:
        if self.exception == "CaseTimeout":
            return "hang"
        if self.exception:
            return "traceback"
        if self.violations:
            return "violation"
        return f"exit {self.code}"


def _digest(path: Path) -> str | None:
    if not path.is_file():
        return None
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _on_alarm(signum, frame):
    raise CaseTimeout()


def run_case(argv: list[str], folder: Path, inputs: list[Path], outputs: list[Path], *,
             time_limit_s: float = 30.0, quiet_stdout: bool = False) -> Outcome:
    """Run ``argv``; return what happened and which property it broke (``Outcome.violations``)."""
    before = {p: _digest(p) for p in inputs}
    existed = {p: p.exists() for p in outputs}
    out, err = io.StringIO(), io.StringIO()
    raw = tempfile.TemporaryFile()  # what reaches file descriptors 1 and 2 past sys.stdout (C extensions)
    saved = [(fd, os.dup(fd)) for fd in (1, 2)]
    for fd, _ in saved:
        os.dup2(raw.fileno(), fd)
    previous = signal.signal(signal.SIGALRM, _on_alarm)
    signal.setitimer(signal.ITIMER_REAL, time_limit_s)
    start = time.monotonic()
    code, exception = None, None
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = _warning_to_stderr
            code = main(argv)
    except CaseTimeout:
        exception = "CaseTimeout"
    except SystemExit as stop:  # argparse: usage errors exit 2, --help exits 0
        code = stop.code if isinstance(stop.code, int) else 2
    except BaseException as exc:  # noqa: BLE001 -- an escaping exception is what the fuzzer looks for
        exception = f"{type(exc).__name__}: {str(exc)[:200]}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
    raw.seek(0)
    leaked = raw.read().decode("utf-8", errors="replace")
    raw.close()
    outcome = Outcome(code=code, seconds=time.monotonic() - start, stdout=out.getvalue(), stderr=err.getvalue(),
                      exception=exception)
    v = outcome.violations
    if leaked.strip():
        v.append(f"printed past sys.stdout/sys.stderr: {leaked.strip().splitlines()[0][:120]}")
    if exception is None and code not in OK_CODES:
        v.append(f"exit code {code}")
    if code != 0:
        for p in outputs:
            if p.exists() and not existed[p]:
                v.append(f"{p.name} written although the exit code is {code}")
        if outcome.stdout.strip() and exception is None:
            v.append("stdout not empty on failure")
        if code in (2, 3) and "error:" not in outcome.stderr:
            v.append("no error line on stderr")
    elif quiet_stdout and outcome.stdout.strip():
        v.append("stdout not empty")
    if "Traceback" in outcome.stdout + outcome.stderr:
        v.append("a traceback was printed")
    for p in folder.rglob("*"):
        if p.name.endswith(".tmp") or ".compasscal-" in p.name:
            v.append(f"temporary left: {p.name}")
    for p, digest in before.items():
        if _digest(p) != digest:
            v.append(f"input changed: {p.name}")
    return outcome


def run_signal_case(argv: list[str], folder: Path, outputs: list[Path], signum: int, delay_s: float, *,
                    time_limit_s: float = 60.0) -> Outcome:
    """Run ``argv`` as a real subprocess; once ``outputs[0]`` exists wait ``delay_s`` and send ``signum``. The
    promises of the exit window: exit 0, or the signal's code (130/143) with a line saying what was written; never
    death by the signal, never "no partial output was left" beside a new file, never a traceback; the file whole."""
    import subprocess
    import sys

    start = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "compasscal.cli.main", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=folder)
    deadline = start + time_limit_s
    while not outputs[0].exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.0005)
    if delay_s:
        time.sleep(delay_s)
    signalled = proc.poll() is None
    if signalled:
        proc.send_signal(signum)
    try:
        out, err = proc.communicate(timeout=max(1.0, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        return Outcome(code=None, seconds=time.monotonic() - start, stdout=out, stderr=err, exception="CaseTimeout")
    outcome = Outcome(code=proc.returncode, seconds=time.monotonic() - start, stdout=out, stderr=err)
    v = outcome.violations
    code = proc.returncode
    expected = {signal.SIGINT: 130, signal.SIGTERM: 143}[signum]
    if code not in (0, expected):
        v.append(f"exit code {code}" + (" (killed by the signal)" if code < 0 else ""))
    if "Traceback" in err or "Exception ignored" in err:
        v.append("a traceback was printed")
    if not outputs[0].exists():
        v.append(f"{outputs[0].name} missing after it had appeared")
    elif code == expected and "after writing" not in err:
        v.append("stopped after the output was in place, but the message does not say it was written")
    elif outputs[0].suffix == ".json":
        try:
            import json
            json.loads(outputs[0].read_text())
        except ValueError:
            v.append(f"{outputs[0].name} is not whole")
    for p in folder.rglob("*"):
        if p.name.endswith(".tmp") or ".compasscal-" in p.name:
            v.append(f"temporary left: {p.name}")
    return outcome


def _warning_to_stderr(message, category, filename, lineno, file=None, line=None):
    import sys

    sys.stderr.write(f"compasscal: warning: {message}\n")


def clear_outputs(outputs: list[Path]) -> None:
    """Remove what a previous case wrote, so each case starts from the same folder."""
    for p in outputs:
        with contextlib.suppress(FileNotFoundError, IsADirectoryError):
            p.unlink()
        sidecar = p.with_name(p.name + ".meta.json")
        with contextlib.suppress(FileNotFoundError):
            sidecar.unlink()


def describe(outcome: Outcome, argv: list[str]) -> str:
    return (f"{outcome.kind}: {' '.join(argv)}\n  exception: {outcome.exception}\n  violations: {outcome.violations}"
            f"\n  stderr: {outcome.stderr[-600:]}\n  stdout: {outcome.stdout[-300:]}")


def real_logs_folder() -> Path:
    return Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "logs"
