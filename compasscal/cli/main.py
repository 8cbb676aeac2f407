"""``compasscal`` entry point: builds the argument parser from the subcommand modules and maps errors to exit codes.

Each subcommand lives in ``compasscal/cli/<name>.py`` with ``register(subparsers)``; the function it sets as
``func`` returns the exit code. API exceptions (``CompassCalError``) become one line on stderr and their exit code:
2 for bad input, 3 for a calibration the data do not support.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
import threading
import warnings

from .. import __version__
from ..errors import CompassCalError

SUBCOMMANDS = ("calibrate", "apply", "simulate", "field", "heading", "vehicle", "extract", "export")
#: exit codes of a command stopped by Ctrl-C (SIGINT) or SIGTERM: 128 + signal number, as a shell reports them
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that open temporaries are removed as for Ctrl-C."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="compasscal",
        description="Calibrate a three-axis magnetometer, compute tilt-compensated true heading, export to autopilots.")
    parser.add_argument("--version", action="version", version=f"compasscal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"compasscal.cli.{name}")
        module.register(sub)
    return parser


def _format_warning(message, category, filename, lineno, line=None):  # one line, no source excerpt
    return f"compasscal: warning: {message}\n"


def _raise_terminated(signum, frame):
    raise Terminated()


@contextlib.contextmanager
def _sigterm_as_exception():
    """SIGTERM handled like Ctrl-C while ``main`` runs (the previous handler is restored afterwards)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupted(err: BaseException) -> bool:
    """An ImportError that a Ctrl-C caused (numpy re-raises it as "C-extensions failed to import")."""
    seen = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, KeyboardInterrupt):
            return True
        err = err.__cause__ or err.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    with _sigterm_as_exception():
        command = "compasscal"
        try:
            warnings.formatwarning = _format_warning
            parser = build_parser()
            args = parser.parse_args(argv)
            if not getattr(args, "func", None):
                parser.print_help()
                return 2
            command = f"compasscal {args.command}"
            return int(args.func(args) or 0)
        except CompassCalError as err:
            print(f"{command}: error: {err}", file=sys.stderr)
            return err.exit_code
        except OSError as err:  # a path the user gave cannot be read or written
            if isinstance(err, BrokenPipeError):
                return 0
            where = f"{err.filename}: " if err.filename else ""
            print(f"{command}: error: {where}{err.strerror or err}", file=sys.stderr)
            return 2
        except Terminated:
            print(f"{command}: terminated (SIGTERM); no partial output was left", file=sys.stderr)
            return EXIT_TERMINATED
        except KeyboardInterrupt:
            print(f"{command}: interrupted; no partial output was left", file=sys.stderr)
            return EXIT_INTERRUPTED
        except ImportError as err:
            if not _interrupted(err):
                raise
            print(f"{command}: interrupted while starting up", file=sys.stderr)
            return EXIT_INTERRUPTED
        except (MemoryError, RecursionError) as err:
            print(f"{command}: error: the input is too large or too deeply nested to handle "
                  f"({err.__class__.__name__})", file=sys.stderr)
            return 2


if __name__ == "__main__":
    sys.exit(main())
