"""``compasscal`` entry point: builds the argument parser from the subcommand modules and maps errors to exit codes.

Each subcommand lives in ``compasscal/cli/<name>.py`` with ``register(subparsers)``; the function it sets as
``func`` returns the exit code. API exceptions (``CompassCalError``) become one line on stderr and their exit code:
2 for bad input, 3 for a calibration the data do not support.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from .. import __version__
from ..errors import CompassCalError

SUBCOMMANDS = ("calibrate", "apply", "simulate", "field", "heading", "vehicle", "extract", "export", "live")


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


def main(argv: list[str] | None = None) -> int:
    warnings.formatwarning = _format_warning
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CompassCalError as err:
        print(f"compasscal {args.command}: error: {err}", file=sys.stderr)
        return err.exit_code
    except OSError as err:  # a path the user gave cannot be read or written
        if isinstance(err, BrokenPipeError):
            return 0
        where = f"{err.filename}: " if err.filename else ""
        print(f"compasscal {args.command}: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("compasscal: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
