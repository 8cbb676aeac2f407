"""An option placed before the command, where compasscal takes only --help and --version, is named in the one-line
error, with where it goes: argparse took the word after an unknown one for the command and named neither
(``compasscal --bogus x calibrate``), and called an option the command has unknown (``--quiet calibrate``)."""

from __future__ import annotations

import re
import shlex

import pytest

from compasscal.cli.common import join_signed_axes
from compasscal.cli.main import main
from compasscal.cli.parser import build_parser, named_command


def _error(argv, capsys) -> str:
    with pytest.raises(SystemExit) as stop:   # argparse's exit, with its one line
        main(argv)
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize("argv", [["--bogus", "calibrate", "x.csv"], ["--bogus", "x", "calibrate", "x.csv"],
                                  ["--bogus=3", "calibrate", "x.csv", "-o", "c.json"]])
def test_an_unknown_option_before_the_command_is_named(argv, capsys):
    line = _error(argv, capsys)
    assert line.startswith(f"compasscal calibrate: error: unrecognized arguments: {argv[0]}, before the command")
    assert "only --help and --version go" in line


@pytest.mark.parametrize("option", [["--quiet"], ["--output", "c.json"]])
def test_an_option_of_the_command_placed_before_it_is_told_where_it_goes(option, capsys):
    line = _error([*option, "calibrate", "x.csv"], capsys)
    assert line.startswith(f"compasscal calibrate: error: {option[0]} before the command: calibrate's options go "
                           f"after its name, compasscal calibrate x.csv {' '.join(option)}"), line


def _printed_command(line: str) -> list[str]:
    """The command line an error prints as the fix (after 'compasscal', up to the help pointer)."""
    found = re.search(r"(compasscal \w+ .*?) \(see 'compasscal", line)
    assert found, line
    return shlex.split(found.group(1))[1:]


#: options before the command, with what calibrate must read from the command line the error prints (the value
#: kept: argparse's parser for the top level took none of them, and ``--output c.json`` lost c.json in the fix)
MEANT = [(["--output", "c.json"], {"output": "c.json"}), (["-o", "c.json"], {"output": "c.json"}),
         (["--output=c.json"], {"output": "c.json"}), (["--out", "c.json"], {"output": "c.json"}),
         (["-qo", "c.json"], {"quiet": True, "output": "c.json"}), (["-qoc.json"], {"quiet": True, "output": "c.json"}),
         (["-oc.json"], {"output": "c.json"}), (["-q", "--units", "uT"], {"quiet": True, "units": "uT"}),
         (["--axes", "-x,y,z"], {"mag_axes": "-x,y,z"}), (["--", "-q"], {"quiet": True}),
         # argparse reads "-o=x" as x (rev1 M2: the fix said "-o =x"); a value that is a command's name is the
         # option's, not the command (rev1 M3: "--output heading calibrate" was read as the command heading)
         (["-o=c.json"], {"output": "c.json"}), (["--output", "heading"], {"output": "heading"}),
         (["-o", "heading"], {"output": "heading"}), (["-qo", "heading"], {"quiet": True, "output": "heading"})]


@pytest.mark.parametrize("before, meant", MEANT)
def test_the_printed_command_reads_as_the_user_meant(before, meant, capsys):
    """Each option before the command, with its value, combined short flags too: one line, exit 2, naming the command
    line that places them after it; that line, run, reads every value as the user meant (and the input too)."""
    line = _error([*before, "calibrate", "x.csv"], capsys)
    assert " before the command" in line, line
    argv = _printed_command(line)
    assert argv[:2] == ["calibrate", "x.csv"] and "--" not in argv, line
    args = build_parser(load=["calibrate"]).parse_args(join_signed_axes(argv))
    assert args.input == "x.csv"
    for name, value in meant.items():
        assert getattr(args, name) == value, (name, line)


def test_a_value_missing_is_shown_as_its_metavar(capsys):
    line = _error(["--output", "calibrate", "x.csv"], capsys)
    assert "compasscal calibrate x.csv --output OUTPUT" in line, line


def test_a_double_dash_before_the_command_is_named(capsys):
    line = _error(["--", "calibrate", "x.csv", "-q"], capsys)
    assert line.startswith("compasscal calibrate: error: -- before the command calibrate: it would make every word "
                           "after it a file name"), line
    assert "drop it, compasscal calibrate x.csv -q" in line


def test_options_after_a_double_dash_are_said_to_be_file_names(capsys):
    line = _error(["calibrate", "--", "x.csv", "-q"], capsys)
    assert "unrecognized arguments: -q; every word after -- is read as a file name" in line, line
    # a file name starting with '-' after -- is what -- is for: only options the parser cannot place are named
    line = _error(["calibrate", "x.csv", "--bogus"], capsys)
    assert "after --" not in line


@pytest.mark.parametrize("word", ["-qz", "-zq"])
def test_combined_flags_with_an_unknown_letter_are_named_whole(word, capsys):
    line = _error([word, "calibrate", "x.csv"], capsys)
    assert line.startswith(f"compasscal calibrate: error: unrecognized arguments: {word}, before the command"), line


def test_without_a_command_the_option_is_named_with_the_commands(capsys):
    line = _error(["--bogus", "x"], capsys)
    assert line.startswith("compasscal: error: unrecognized arguments: --bogus: only --help and --version go "
                           "before a command; name one of calibrate,")


def test_help_and_version_before_the_command_are_still_argparse_s(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--bogus", "calibrate", "--help"])
    assert done.value.code == 0 and "usage: compasscal calibrate" in capsys.readouterr().out
    with pytest.raises(SystemExit) as done:
        main(["--vers"])
    assert done.value.code == 0 and capsys.readouterr().out.startswith("compasscal ")


def test_the_command_after_an_option_s_value_is_loaded_for_the_error():
    assert named_command(["--output", "c.json", "calibrate", "x.csv"]) == "calibrate"
    assert named_command(["calibrat", "x.csv"]) is None
