"""``compasscal`` entry point: maps errors, interrupts and signals to one line on stderr and an exit code.

API exceptions (``CompassCalError``) become one line and their exit code: 2 for bad input, 3 for a calibration the
data do not support. Ctrl-C exits 130 and SIGTERM 143 (128 + signal number, as a shell reports them), after the
temporaries of any file being written are removed (``compasscal.core.atomic``).

This module imports only ``os``, ``signal``, ``sys`` and ``threading`` (all already loaded or cheap) at load time, and everything else inside ``main`` once its handlers
are in place: a Ctrl-C while numpy and scipy are still loading is then one line, not a traceback (or numpy's
misleading "C-extensions failed to import", which is how an interrupted extension import surfaces).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Any

#: optional dependencies -> the extra that installs them (pyproject.toml [project.optional-dependencies])
EXTRAS = {"pyulog": "logs", "pymavlink": "logs", "rosbags": "logs", "matplotlib": "report", "starlette": "live",
          "uvicorn": "live", "serial": "live", "dask": "fleet", "distributed": "fleet", "pyarrow": "fleet"}
#: BLAS thread settings the command line gives one thread unless the user set them (``_one_blas_thread``)
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143
#: a signal that arrives inside the import machinery is delivered again after this long (s)
REDELIVER_S = 0.01


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that open temporaries are removed as for Ctrl-C."""


class _Signals:
    """Our SIGINT/SIGTERM handlers while ``main`` runs; remembers that one fired (C code may turn the exception
    into an ImportError), and restores the previous handlers afterwards.

    Once the outcome is settled (the command returned, or its failure is being reported) a signal changes nothing:
    it is ignored, and as the program's entry point (``entry``) it stays ignored through the interpreter's exit, so
    that a run that has written its output is not reported as killed (exit -15) or interrupted (a traceback from an
    atexit callback). A signal during a rename into place (``compasscal.core.atomic.committing``) is deferred until the
    rename is recorded, so the message says what was written."""

    def __init__(self, entry: bool = False) -> None:
        self.received: int | None = None
        self.previous: dict[int, Any] = {}
        self.settled = False
        self.entry = entry
        self._mask: set[int] | None = None

    def _handle(self, signum, frame):
        if self.settled:
            return
        self.received = signum
        # getattr: the signal may land while compasscal.core.atomic itself is still being imported
        committing = getattr(sys.modules.get("compasscal.core.atomic"), "committing", None)
        if committing is not None and committing():
            threading.Timer(REDELIVER_S, os.kill, (os.getpid(), signum)).start()
            return
        if frame is not None and frame.f_code.co_filename.startswith("<frozen importlib"):
            # an exception raised inside the import machinery's own callbacks is printed by Python as "Exception
            # ignored ... Traceback" and lost: deliver the signal again a moment later, outside them
            threading.Timer(REDELIVER_S, os.kill, (os.getpid(), signum)).start()
            return
        raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()

    def __enter__(self) -> "_Signals":
        # held back while the handlers go in and until ``main`` is inside its ``try`` (``release``): a signal in
        # between would otherwise raise outside every ``except`` and print a traceback
        if hasattr(signal, "pthread_sigmask") and threading.current_thread() is threading.main_thread():
            self._mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous = signal.getsignal(signum)
            if signum == signal.SIGINT and previous is not signal.default_int_handler:
                continue  # someone (a test runner, an embedding program) chose its own Ctrl-C handling
            try:
                self.previous[signum] = signal.signal(signum, self._handle)
            except ValueError:  # not the main thread: signals stay as they are
                break
        return self

    def release(self) -> None:
        """Deliver any signal held back by ``__enter__`` (from here on it lands in ``main``'s ``try``)."""
        if self._mask is not None:
            mask, self._mask = self._mask, None
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)

    def __exit__(self, *exc) -> None:
        for signum, previous in self.previous.items():
            signal.signal(signum, signal.SIG_IGN if self.entry else previous)
        self.release()


def _stopped(command: str, what: str) -> str:
    """The line for a run stopped by a signal: what was written completely (``compasscal.core.atomic``), if anything."""
    delivered = getattr(sys.modules.get("compasscal.core.atomic"), "delivered", None)
    written = delivered() if delivered is not None else ()
    if not written:
        return f"{command}: {what}; no partial output was left"
    names = written[0] if len(written) == 1 else f"{written[0]} and {len(written) - 1} other file(s)"
    return f"{command}: {what} after writing {names} (complete); nothing partial was left"


#: errno name -> what to do about an OSError the user's paths met (the message then names the problem and the fix)
_OS_ERROR_FIXES = {"EPERM": "the system does not allow writing there: give a path in a folder of your own",
                   "EACCES": "give a path you may read (input) or write (output), or change its permissions",
                   "EROFS": "the file system is read-only: write the output elsewhere",
                   "ENOSPC": "the disk is full: free space or write the output elsewhere",
                   "EDQUOT": "the disk quota is used up: free space or write the output elsewhere",
                   "ENOENT": "check the path", "ENOTDIR": "a part of the path is a file, not a folder: check it",
                   "EISDIR": "give a file name, not a folder", "ENAMETOOLONG": "give a shorter name",
                   "EEXIST": "remove it or give another name"}


def _os_error_fix(err: OSError) -> str:
    """'; <the fix>' for ``err``'s errno (``_OS_ERROR_FIXES``), or '' when there is none to name."""
    import errno

    fix = _OS_ERROR_FIXES.get(errno.errorcode.get(err.errno or 0, ""))
    return f"; {fix}" if fix else ""


def _one_blas_thread() -> None:
    """One BLAS thread for the command line, unless the user chose a number: its products are tall and narrow
    (N x 3..10), which BLAS threads do not speed up, and on a busy machine their spinning slowed the 1-hour flight
    fit 2.3x (3.55 s against 1.51 s at load 3; README "Where users wait"). Only before numpy loads BLAS."""
    if "numpy" not in sys.modules:
        for name in BLAS_THREAD_VARIABLES:
            os.environ.setdefault(name, "1")


def main(argv: list[str] | None = None) -> int:
    if argv is None:   # the program itself, not a caller of main() in a process that already chose
        _one_blas_thread()
    with _Signals(entry=argv is None) as signals:
        command = "compasscal"
        errors = sys.stderr  # a failure is reported even with --quiet
        try:
            signals.release()
            import os
            import warnings

            from ..core.atomic import forget_delivered
            from ..core.errors import CompassCalError
            from .common import Progress, join_signed_axes, refuse_empty_outputs
            from .parser import build_parser, format_warning, named_commands

            warnings.formatwarning = format_warning
            forget_delivered()
            words = join_signed_axes(sys.argv[1:] if argv is None else list(argv))
            # only the command named is imported (the others are listed by name): --help starts at once
            parser = build_parser(load=named_commands(words))
            args = parser.parse_args(words)
            if not getattr(args, "func", None):
                parser.print_help()
                return 2
            command = f"compasscal {args.command}"
            with warnings.catch_warnings(), open(os.devnull, "w") as devnull:
                if getattr(args, "quiet", False):
                    warnings.simplefilter("ignore")
                    sys.stderr = devnull
                elif getattr(args, "verbose", False):
                    warnings.simplefilter("always")
                    Progress.force = True
                try:
                    refuse_empty_outputs(args)
                    code = int(args.func(args) or 0)
                    signals.settled = True
                    return code
                except CompassCalError as err:
                    print(f"{command}: error: {err}", file=errors)
                    return err.exit_code
                finally:
                    sys.stderr = errors
                    Progress.force = None
        except OSError as err:  # a path the user gave cannot be read or written
            if isinstance(err, BrokenPipeError):
                return 0
            where = f"{err.filename}: " if err.filename else ""
            print(f"{command}: error: {where}{err.strerror or err}{_os_error_fix(err)}", file=errors)
            return 2
        except Terminated:
            signals.settled = True
            print(_stopped(command, "terminated (SIGTERM)"), file=errors)
            return EXIT_TERMINATED
        except KeyboardInterrupt:
            signals.settled = True
            print(_stopped(command, "interrupted"), file=errors)
            return EXIT_INTERRUPTED
        except ModuleNotFoundError as err:
            top = (err.name or "").split(".")[0]
            if top in EXTRAS:
                print(f"{command}: error: this needs {top}, which is not installed: "
                      f"pip install 'compasscal[{EXTRAS[top]}]' (or 'compasscal[all]')", file=errors)
                return 2
            if signals.received is None:
                raise
            print(f"{command}: interrupted while starting up", file=errors)
            return EXIT_TERMINATED if signals.received == signal.SIGTERM else EXIT_INTERRUPTED
        except ImportError:
            if signals.received is None:
                raise
            print(f"{command}: interrupted while starting up", file=errors)
            return EXIT_TERMINATED if signals.received == signal.SIGTERM else EXIT_INTERRUPTED
        except (MemoryError, RecursionError) as err:
            print(f"{command}: error: the input is too large or too deeply nested to handle "
                  f"({err.__class__.__name__})", file=errors)
            return 2


if __name__ == "__main__":
    sys.exit(main())
