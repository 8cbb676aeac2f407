"""The ``compasscal`` argument parser, built from the subcommand modules.

Each subcommand lives in ``compasscal/cli/<name>.py`` with ``register(subparsers)``; the function it sets as
``func`` returns the exit code. Its one-line help is here, in ``COMMANDS``, so that ``compasscal --help`` can list
every subcommand without importing any of them: a subcommand module imports what its command uses (the pipeline,
scipy, the log readers), and only the command named on the command line is loaded (``build_parser(load=...)``).
"""

from __future__ import annotations

import argparse
import importlib
import shlex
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


def _axes_hint(message: str) -> str:
    """argparse's "--axes: expected one argument" for ``--axes -x`` (a spec starting with '-' reads as an option;
    a word with a comma is joined before parsing, ``common.join_signed_axes``): the fix is the '=' form."""
    for option in ("--accel-axes", "--axes"):
        if message == f"argument {option}: expected one argument":
            return (f"{option} needs an axis spec (three signed sensor axes); one that starts with '-' goes "
                    f"after '=': {option}=-x,y,z")
    return message


class OneLineParser(argparse.ArgumentParser):
    """A usage error is one line naming the problem and where the options are explained, not the usage block
    (12 lines for some commands, in which the one line that matters is easy to miss); exit 2 as argparse."""

    def error(self, message: str):
        sys.stderr.write(f"{self.prog}: error: {_axes_hint(message)} (see '{self.prog} --help')\n")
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
            # after "--" every word is a file name to argparse (for a name starting with '-'): an option there is not
            # one, which the bare "unrecognized" does not say
            after = words[words.index("--") + 1:] if "--" in words else []
            hint = ("; every word after -- is read as a file name, not an option: put the options before --"
                    if any(w.startswith("-") and w in after for w in extras) else "")
            command.error(f"unrecognized arguments: {' '.join(extras)}{hint}")
        return parsed

    def _options_first(self, words: list[str], commands: dict[str, argparse.ArgumentParser]) -> None:
        """The error for an option placed before the command, where only --help and --version go: argparse would
        report it as the command's unknown one (``compasscal --quiet calibrate``: an option calibrate has), or take
        the word after it for the command and name neither (``compasscal --bogus x calibrate``). An option of the
        command is named with its value (``--output c.json``, ``-qo c.json``: read as the command reads them,
        ``_as_the_command_reads``) in the command line that places them after it; a ``--`` before the command (which
        would make every option after it a file name) is named, with the same command line without it."""
        # the command is the first of its names that is no option's value (``--output heading calibrate``: heading
        # is --output's, as calibrate reads the words before it); where each is one, the first (``--output
        # calibrate x.csv``: the value is missing)
        named = [i for i, w in enumerate(words) if w in commands]
        at = next((i for i in named if not _wants_value(words[:i], commands[words[i]])), named[0] if named else len(words))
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
        moved, unknown, _ = _as_the_command_reads(words[:at], command)
        if unknown:
            command.error(f"unrecognized arguments: {' '.join(unknown)}, before the command {name}, where only "
                          "--help and --version go")
        line = shlex.join(["compasscal", name, *words[at + 1:], *moved])
        if "--" in words[:at]:
            command.error(f"-- before the command {name}: it would make every word after it a file name, and "
                          f"{name}'s options go after its name: drop it, {line}")
        command.error(f"{' '.join(w for w in before if w != '--')} before the command: {name}'s options go after "
                      f"its name, {line}")

    def _subcommands(self) -> dict[str, argparse.ArgumentParser]:
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                return dict(action.choices)
        return {}


def _wants_value(words: list[str], command: argparse.ArgumentParser) -> bool:
    """Whether the last of ``words``, as ``command`` reads them, is an option still wanting its value: the word after
    them is that value, not a command."""
    return bool(words) and words[-1] != "--" and _as_the_command_reads(words, command)[2]


def _as_the_command_reads(words: list[str], command: argparse.ArgumentParser) -> tuple[list[str], list[str], bool]:
    """``words`` (those before the command) as ``command`` would read them after its name: its options, each with
    the value it takes (the next word, or the rest of a short flag's word: ``-qo c.json``, ``-oc.json``; a value
    missing shown as its metavar), the words that are none of its options, and whether the last option's value
    is missing. Words no option takes (a stray value) are kept in place; ``--`` is dropped (the caller names
    it). ``-o=x`` is ``-o x``, as argparse reads it."""
    moved: list[str] = []
    unknown: list[str] = []
    options = command._option_string_actions
    i, missing = 0, False
    while i < len(words):
        word, i, missing = words[i], i + 1, False
        if word == "--" or not word.startswith("-") or word == "-":
            moved.extend([] if word == "--" else [word])
            continue
        if word.startswith("--"):
            action = _long_option(options, word.split("=", 1)[0])
            if action is None:
                unknown.append(word)
            elif "=" in word or action.nargs == 0:
                moved.append(word)
            elif i < len(words) and words[i] != "--":
                moved.extend([word, words[i]])
                i += 1
            else:
                moved.extend([word, _metavar(action)])
                missing = True
            continue
        # short flags, combined as argparse combines them: each a flag until one that takes a value
        for k, letter in enumerate(word[1:], start=1):
            action = options.get(f"-{letter}")
            if action is None:
                unknown.append(word)
                break
            if action.nargs != 0:
                rest = word[k + 1:]
                if k == 1 and rest.startswith("="):   # argparse splits "-o=x" at its "=" (the option alone before it)
                    rest = rest[1:]
                if rest:
                    moved.extend([f"-{letter}", rest])
                elif i < len(words) and words[i] != "--":
                    moved.extend([f"-{letter}", words[i]])
                    i += 1
                else:
                    moved.extend([f"-{letter}", _metavar(action)])
                    missing = True
                break
            moved.append(f"-{letter}")
    return moved, unknown, missing


def _long_option(options: dict[str, argparse.Action], name: str) -> argparse.Action | None:
    """The action of a long option, or of the one option it is a prefix of (as argparse expands ``--out``)."""
    if name in options:
        return options[name]
    found = {action for option, action in options.items() if option.startswith("--") and option.startswith(name)}
    return found.pop() if len(found) == 1 else None


def _metavar(action: argparse.Action) -> str:
    """What an option's value is called in its help (for a value missing)."""
    return str(action.metavar or action.dest.upper())


def named_command(argv: list[str]) -> str | None:
    """The subcommand ``argv`` names, or None (``--help``, ``--version``, nothing, or a word that is none): the
    top-level parser takes no option with a value, so the first word that is not an option is the command, unless
    an option was placed before it with its value (``--output c.json calibrate``): then the first word that is one,
    loaded for the error that names the option (``OneLineParser._options_first``)."""
    word = next((w for w in argv if not w.startswith("-")), None)
    if word in COMMANDS or word is None:
        return word
    return next((w for w in argv if w in COMMANDS), None)


def named_commands(argv: list[str]) -> list[str]:
    """The subcommands ``argv`` may name, to load (nothing for ``--help``, ``--version``, nothing, or a word that is
    none): the top-level parser takes no option with a value, so the first word that is not an option is the
    command, unless an option was placed before it, which may take it as its value (``--output heading calibrate``):
    then the next that is one too, up to one after a word that is no option. ``OneLineParser._options_first`` tells
    which is the command (the options' values known from its parser) in the error that names the option."""
    found: list[str] = []
    for k, word in enumerate(argv):
        if word.startswith("-") or word not in COMMANDS:
            continue
        found.append(word)
        before = argv[k - 1] if k else ""
        if not (before.startswith("-") and before != "--" and "=" not in before):
            break
    return found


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
        if action.help and "-o" in action.option_strings and action.metavar != "DIR":   # fleet -o: a folder
            action.help = f"{action.help.rstrip('. ')}; {REPLACES}"
        elif action.help and "--report" in action.option_strings and action.metavar == "DIR":
            action.help = f"{action.help.rstrip('. ')}; {REPORT_REPLACES}"


def format_warning(message, category, filename, lineno, line=None):  # one line, no source excerpt
    return f"compasscal: warning: {message}\n"
