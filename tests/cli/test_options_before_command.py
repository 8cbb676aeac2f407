"""An option placed before the command, where compasscal takes only --help and --version, is named in the one-line
error, with where it goes: argparse took the word after an unknown one for the command and named neither
(``compasscal --bogus x calibrate``), and called an option the command has unknown (``--quiet calibrate``)."""

from __future__ import annotations

import pytest

from compasscal.cli.main import main
from compasscal.cli.parser import named_command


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
                           f"after its name, compasscal calibrate ... {option[0]}"), line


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
