"""Run one fuzz case through ``compasscal.cli.main.main`` in-process and check the promises of the command line.

A case is an argv, a folder, the input files it reads and the output paths it may write. The properties:

* the exit code is 0, 2 or 3, and no exception escapes ``main``;
* it ends within the time limit (a SIGALRM timer raises ``CaseTimeout`` where the program is);
* nothing appears at an output path unless the exit code is 0;
* no temporary file is left in the folder (``compasscal.atomic``'s named temporaries or any ``*.tmp``);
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
