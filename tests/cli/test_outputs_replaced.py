"""An existing output is replaced, the same way by every command (badinput3): without a prompt, atomically, the new
file complete; a run that fails leaves the old file as it was; every -o / --report help says so."""

from __future__ import annotations

import pytest

from compasscal.cli.main import main
from compasscal.cli.parser import REPLACES, REPORT_REPLACES, SUBCOMMANDS, build_parser
from _support.pipeline_helpers import simulated_calibration
from _support.shared_data import shared_data

OLD = "an older file of the same name\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return simulated_calibration(tmp_path_factory.mktemp("replace"), seed=6)


def _argv(command: str, rec, cal, out) -> list[str]:
    return {"simulate": ["simulate", "-n", "200", "--seed", "1", "-o", str(out)],
            "calibrate": ["calibrate", str(rec), "-o", str(out)],
            "apply": ["apply", str(cal), str(rec), "-o", str(out)],
            "heading": ["heading", str(rec), "--cal", str(cal), "-o", str(out)],
            "extract": ["extract", str(rec), "-o", str(out), "--no-meta"],
            "export json": ["export", str(cal), "--format", "json", "-o", str(out)],
            "export c": ["export", str(cal), "--format", "c", "-o", str(out)],
            "export matlab": ["export", str(cal), "--format", "matlab", "-o", str(out)],
            "export ardupilot": ["export", str(cal), "--format", "ardupilot", "--allow-rotation-loss",
                                 "-o", str(out)],
            "flight": ["flight", str(shared_data("logs/px4_sitl_tagged_params.ulg")), "-o", str(out)],  # tuning
            }[command]


@pytest.mark.parametrize("command", ["simulate", "calibrate", "apply", "heading", "extract", "export json",
                                     "export c", "export matlab", "export ardupilot", "flight"])
def test_an_existing_output_is_replaced_whole_and_keeps_its_mode(command, files, tmp_path, capsys):
    rec, cal = files
    out = tmp_path / ("out.csv" if command == "simulate" else "out.txt")   # simulate writes .csv names only
    out.write_text(OLD)
    out.chmod(0o640)
    assert main(_argv(command, rec, cal, out) + ["-q"]) == 0, capsys.readouterr().err
    text = out.read_text()
    assert OLD not in text and text.endswith("\n")
    assert out.stat().st_mode & 0o777 == 0o640
    assert "replace" not in capsys.readouterr().err.lower()   # no prompt, no question: the help says it


@pytest.mark.parametrize("command,extra,code", [("calibrate", [], 3), ("apply", ["--units", "nT"], 2),
                                                ("heading", ["--accel-units", "g"], 2)])
def test_a_run_that_fails_leaves_the_old_file(command, extra, code, files, tmp_path, capsys):
    rec, cal = files
    if command == "calibrate":   # too few samples for any model: a refusal
        rec = tmp_path / "short.csv"
        assert main(["simulate", "-n", "8", "-o", str(rec), "-q"]) == 0
    out = tmp_path / "out.txt"
    out.write_text(OLD)
    assert main(_argv(command, rec, cal, out) + extra + ["-q"]) == code
    assert out.read_text() == OLD
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []   # no temporary left


def test_every_output_option_says_an_existing_file_is_replaced():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.choices and "calibrate" in a.choices).choices
    said = 0
    for name in SUBCOMMANDS:
        for action in sub[name]._actions:
            if "-o" in action.option_strings and action.metavar == "DIR":   # fleet -o: a folder, no file replaced
                assert REPLACES not in action.help, (name, action.help)
            elif "-o" in action.option_strings:
                assert action.help.endswith(REPLACES), (name, action.help)
                said += 1
            elif "--report" in action.option_strings and action.metavar == "DIR":
                assert action.help.endswith(REPORT_REPLACES), (name, action.help)
    # every command that writes a file by -o: apply, calibrate, export, extract, flight, heading, live, simulate,
    # vehicle
    assert said == 9
    assert REPLACES in parser.format_help().replace("\n", " ").replace("  ", " ")
