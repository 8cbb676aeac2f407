"""The ``compasscal`` argument parser, built from the subcommand modules.

Each subcommand lives in ``compasscal/cli/<name>.py`` with ``register(subparsers)``; the function it sets as
``func`` returns the exit code. Its one-line help is here, in ``COMMANDS``, so that ``compasscal --help`` can list
every subcommand without importing any of them: a subcommand module imports what its command uses (the pipeline,
scipy, the log readers), and only the command named on the command line is loaded (``build_parser(load=...)``).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Iterable

from .._version import __version__

#: every subcommand, in the order ``--help`` lists them, with its one-line help
COMMANDS = {
    "calibrate": "fit a calibration to a recording",
    "apply": "apply a calibration file to a recording",
    "simulate": "write a synthetic recording with known truth",
    "field": "geomagnetic field (WMM2025, WMMHR2025 or IGRF-14) at a place and date: declination, inclination, "
             "intensity",
    "heading": "tilt-compensated magnetic and true heading of a recording",
    "vehicle": "calibrate on a vehicle that cannot be tipped over (paper sec. 4.2)",
    "flight": "calibrate from a flight log (attitude + field model, motor current)",
    "extract": "convert a log (PX4 ULog, ArduPilot .bin, ROS bag) to compasscal's CSV table",
    "export": "write a calibration as autopilot parameters, a C header or JSON",
    "live": "live calibration in a local web page (serial, UDP, stdin, MAVLink, replay)",
    "fleet": "calibrate a fleet's logs on a Dask cluster; compass health per vehicle",
}
SUBCOMMANDS = tuple(COMMANDS)

#: what every command does with an output that exists (``compasscal.core.atomic``), said in every -o / --report help
REPLACES = "an existing file is replaced without asking, atomically (never half-written; a failure leaves it as it was)"
REPORT_REPLACES = "the report's files that exist are replaced, atomically; other files in DIR are left alone"
OUTPUTS = ("Outputs (-o, --report, exports): " + REPLACES + ". A symlink is written through to its target; a "
           "directory, device, FIFO or read-only file is refused, and so is an output that is also an input.")


class OneLineParser(argparse.ArgumentParser):
    """A usage error is one line naming the problem and where the options are explained, not the usage block
    (12 lines for some commands, in which the one line that matters is easy to miss); exit 2 as argparse."""

    def error(self, message: str):
        sys.stderr.write(f"{self.prog}: error: {message} (see '{self.prog} --help')\n")
        raise SystemExit(2)

    def parse_args(self, args=None, namespace=None):
        """As argparse's, but words no option takes are the subcommand's error (``compasscal vehicle: error:``,
        pointing at its --help), not the top level's: argparse collects them across the subparsers and reports
        them from the top (referee refb L7). An option before the command is named there too (``_options_first``)."""
        words = sys.argv[1:] if args is None else list(args)
        commands = self._subcommands()
        if commands:
            self._options_first(words, commands)
        parsed, extras = self.parse_known_args(words, namespace)
        if extras:
            command = self._subcommands().get(getattr(parsed, "command", None) or "", self)
            command.error(f"unrecognized arguments: {' '.join(extras)}")
        return parsed

    def _options_first(self, words: list[str], commands: dict[str, argparse.ArgumentParser]) -> None:
        """The error for an option placed before the command, where only --help and --version go: argparse would
        report it as the command's unknown one (``compasscal --quiet calibrate``: an option calibrate has), or take
        the word after it for the command and name neither (``compasscal --bogus x calibrate``)."""
        at = next((i for i, w in enumerate(words) if w in commands), len(words))
        before = [w for w in words[:at] if w.startswith("-") and w != "-"]
        # --help (anywhere: the help is shown, as argparse shows it) and --version before the command, or a prefix
        # argparse expands to one, are argparse's own
        if not before or any(w == "-h" or (len(w) > 2 and "--help".startswith(w)) for w in words) or \
                any(len(w) > 2 and "--version".startswith(w) for w in before):
            return
        listed = " ".join(before)
        if at == len(words):
            self.error(f"unrecognized arguments: {listed}: only --help and --version go before a command; name one "
                       f"of {', '.join(commands)} first, its options after it")
        name, command = words[at], commands[words[at]]
        unknown = [w for w in before if w.split("=", 1)[0] not in command._option_string_actions]
        if unknown:
            command.error(f"unrecognized arguments: {' '.join(unknown)}, before the command {name}, where only "
                          "--help and --version go")
        command.error(f"{listed} before the command: {name}'s options go after its name, "
                      f"compasscal {name} ... {listed}")

    def _subcommands(self) -> dict[str, argparse.ArgumentParser]:
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                return dict(action.choices)
        return {}


def named_command(argv: list[str]) -> str | None:
    """The subcommand ``argv`` names, or None (``--help``, ``--version``, nothing, or a word that is none): the
    top-level parser takes no option with a value, so the first word that is not an option is the command, unless
    an option was placed before it with its value (``--output c.json calibrate``): then the first word that is one,
    loaded for the error that names the option (``OneLineParser._options_first``)."""
    word = next((w for w in argv if not w.startswith("-")), None)
    if word in COMMANDS or word is None:
        return word
    return next((w for w in argv if w in COMMANDS), None)


def build_parser(load: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The parser with the subcommands in ``load`` complete (None: every one). The others are listed with their
    help, without options: enough for ``compasscal --help`` and for naming an unknown command, and nothing of
    theirs is imported."""
    wanted = SUBCOMMANDS if load is None else tuple(load)
    parser = OneLineParser(
        prog="compasscal",
        description="Calibrate a three-axis magnetometer, compute tilt-compensated true heading, export to autopilots.",
        epilog=OUTPUTS)
    parser.add_argument("--version", action="version", version=f"compasscal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        if name in wanted:
            importlib.import_module(f"compasscal.cli.{name}").register(sub)
        else:
            sub.add_parser(name, help=COMMANDS[name])
    for command in sub.choices.values():
        _say_outputs_are_replaced(command)
        talk = command.add_mutually_exclusive_group()
        talk.add_argument("-q", "--quiet", action="store_true",
                          help="nothing on standard error but a failure's one-line error (no warnings, notes or "
                               "progress), and no summary on standard output when the results go to a file or a "
                               "document (a summary that is the only output is still printed)")
        talk.add_argument("-v", "--verbose", action="store_true",
                          help="progress on standard error even when it is not a terminal, and every warning, "
                               "repeated ones too")
    return parser


def _say_outputs_are_replaced(command: argparse.ArgumentParser) -> None:
    """Every command's -o and --report help ends with what happens to an existing output: one wording for all."""
    for action in command._actions:
        if action.help and "-o" in action.option_strings:
            action.help = f"{action.help.rstrip('. ')}; {REPLACES}"
        elif action.help and "--report" in action.option_strings and action.metavar == "DIR":
            action.help = f"{action.help.rstrip('. ')}; {REPORT_REPLACES}"


def format_warning(message, category, filename, lineno, line=None):  # one line, no source excerpt
    return f"compasscal: warning: {message}\n"
