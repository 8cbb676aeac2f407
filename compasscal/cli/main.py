"""``compasscal`` entry point: builds the argument parser from the subcommand modules and maps errors to exit codes.

Each subcommand lives in ``compasscal/cli/<name>.py`` with ``register(subparsers)``; the function it sets as
``func`` returns the exit code. API exceptions (``CompassCalError``) become one line on stderr and their exit code:
2 for bad input, 3 for a calibration the data do not support.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

from .._version import __version__
from ..errors import CompassCalError
from .common import Progress

#: optional dependencies -> the extra that installs them (pyproject.toml [project.optional-dependencies])
EXTRAS = {"pyulog": "logs", "pymavlink": "logs", "rosbags": "logs", "matplotlib": "report",
          "dask": "fleet", "distributed": "fleet", "pyarrow": "fleet"}

SUBCOMMANDS = ("calibrate", "apply", "simulate", "field", "heading", "vehicle", "flight", "extract", "export", "fleet")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="compasscal",
        description="Calibrate a three-axis magnetometer, compute tilt-compensated true heading, export to autopilots.")
    parser.add_argument("--version", action="version", version=f"compasscal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"compasscal.cli.{name}")
        module.register(sub)
    for command in sub.choices.values():
        talk = command.add_mutually_exclusive_group()
        talk.add_argument("-q", "--quiet", action="store_true",
                          help="nothing on standard error but a failure's one-line error (no warnings, notes or "
                               "progress)")
        talk.add_argument("-v", "--verbose", action="store_true",
                          help="progress on standard error even when it is not a terminal, and every warning, "
                               "repeated ones too")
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
    errors = sys.stderr  # a failure is reported even with --quiet
    with warnings.catch_warnings(), open(os.devnull, "w") as devnull:
        if getattr(args, "quiet", False):
            warnings.simplefilter("ignore")
            sys.stderr = devnull
        elif getattr(args, "verbose", False):
            warnings.simplefilter("always")
            Progress.force = True
        try:
            return _run(args, errors)
        finally:
            sys.stderr = errors
            Progress.force = None


def _run(args: argparse.Namespace, errors) -> int:
    """The subcommand, with API errors as one line on ``errors`` and their exit code."""
    try:
        return int(args.func(args) or 0)
    except CompassCalError as err:
        print(f"compasscal {args.command}: error: {err}", file=errors)
        return err.exit_code
    except OSError as err:  # a path the user gave cannot be read or written
        if isinstance(err, BrokenPipeError):
            return 0
        where = f"{err.filename}: " if err.filename else ""
        print(f"compasscal {args.command}: error: {where}{err.strerror or err}", file=errors)
        return 2
    except ModuleNotFoundError as err:
        top = (err.name or "").split(".")[0]
        if top not in EXTRAS:
            raise
        print(f"compasscal {args.command}: error: this needs {top}, which is not installed: "
              f"pip install 'compasscal[{EXTRAS[top]}]' (or 'compasscal[all]')", file=errors)
        return 2
    except KeyboardInterrupt:
        print("compasscal: interrupted", file=errors)
        return 130


if __name__ == "__main__":
    sys.exit(main())
