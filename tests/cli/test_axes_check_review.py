"""A reviewer's findings on the axes check of extracted tables (cli.common.require_same_axes): a table extracted
with a left-handed mapping was refused by apply and heading as left-handed (the mapping composed with the extract's
lost its '!'); a calibration fitted to a table on standard input (provenance source_format csv: relative to the
table) was re-based onto the log, so apply on the table warned with advice that breaks every sample and --axes
given again (mapping it twice) passed silently; an older file with only input_axes likewise."""

from __future__ import annotations

import argparse
import io
import json
import sys
import warnings
from types import SimpleNamespace

import pytest

from compasscal.cli.common import require_same_axes
from compasscal.cli.main import main
from compasscal.core.errors import InputError
from compasscal.simulation import simulate
from _support.cli_errors import run_told
from _support.log_writers import write_dataflash

MAPPED = "fitted to readings mapped with"


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """A DataFlash log of a full rotation (magnetometer only)."""
    folder = tmp_path_factory.mktemp("review")
    sim = simulate(800, motion="sphere", noise_std=0.3, seed=11).recording
    path, _ = write_dataflash(folder / "log.bin", {0: sim.mag * 10.0}, {"COMPASS_DEV_ID": 1.0})  # uT -> mGauss
    return path


FIT = ["--no-accel", "--model", "full", "--max-heading-error", "90", "-q"]


_run = run_told


def _verbs(cal, table):
    return (["apply", str(cal), str(table)], ["heading", "--cal", str(cal), str(table)])


def test_a_table_extracted_left_handed_takes_its_own_calibration(log, tmp_path, capsys):
    table, cal = tmp_path / "lh.csv", tmp_path / "lh.json"
    assert main(["extract", str(log), "--axes", "x,y,-z!", "-o", str(table)]) == 0
    assert main(["calibrate", str(table), *FIT, "-o", str(cal)]) == 0
    for verb in _verbs(cal, table):
        code, err = _run(verb + ["-o", str(tmp_path / "out.csv")], capsys)
        assert code == 0 and "left-handed" not in err and MAPPED not in err, err
    # the log read without the mapping is refused, and the fix it names is one the option accepts
    code, err = _run(["apply", str(cal), str(log), "-o", str(tmp_path / "log.csv")], capsys)
    assert code == 2 and "pass --axes x,y,-z! --accel-axes x,y,-z!" in err, err
    assert main(["apply", str(cal), str(log), "--axes", "x,y,-z!", "-o", str(tmp_path / "log.csv")]) == 0


def test_a_calibration_of_the_table_on_stdin_is_judged_relative_to_the_table(log, tmp_path, capsys, monkeypatch):
    table, cal = tmp_path / "flu.csv", tmp_path / "stdin.json"
    assert main(["extract", str(log), "--axes", "flu", "-o", str(table)]) == 0
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(table.read_bytes())))
    assert main(["calibrate", "-", "--units", "mgauss", *FIT, "-o", str(cal)]) == 0
    assert json.loads(cal.read_text())["provenance"]["source_format"] == "csv"
    for verb in _verbs(cal, table):
        code, err = _run(verb + ["-o", str(tmp_path / "once.csv")], capsys)
        assert code == 0 and MAPPED not in err, err
        out = tmp_path / "twice.csv"
        code, err = _run(verb + ["--axes", "flu", "-o", str(out)], capsys)
        assert code == 2 and MAPPED in err and "pass --axes frd --accel-axes frd" in err and not out.exists(), err


EXTRACTED = {"metadata": {"format": "dataflash"}, "remapped": {"axes": "flu", "accel_axes": None}}


def _args(axes=None) -> argparse.Namespace:
    return argparse.Namespace(mag_axes=axes, accel_axes=None)


def test_an_older_file_with_only_input_axes_of_a_table_is_judged_relative_to_it():
    """Fitted to an extracted table by name before the provenance recorded its mapping: input_axes is the table's."""
    cal = SimpleNamespace(metadata={"input_axes": {"mag": "frd", "accel": "frd"},
                                    "provenance": {"source_format": "dataflash", "extracted_table": "flu.csv"}})
    require_same_axes(cal, _args(), extracted=EXTRACTED)
    with pytest.raises(InputError, match="pass --axes frd"):
        require_same_axes(cal, _args("flu"), extracted=EXTRACTED)


def test_a_calibration_of_the_log_itself_is_still_re_based():
    """Fitted to the log (or to the CSV the table came from, by fingerprint): the table is the source mapped."""
    for prov in ({"source_format": "dataflash", "axes": {"mag": "flu"}},
                 {"source_format": "csv", "axes": {"mag": "flu"}, "fingerprint": {"sha256": "ab", "size_bytes": 1}}):
        source = {"metadata": {"format": prov["source_format"], "fingerprint": {"sha256": "ab", "size_bytes": 1}},
                  "remapped": {"axes": "flu"}}
        cal = SimpleNamespace(metadata={"provenance": prov})
        require_same_axes(cal, _args(), extracted=source)
        with pytest.raises(InputError, match="drop --axes and --accel-axes"):
            require_same_axes(cal, _args("flu"), extracted=source)


def test_an_older_sidecar_without_a_fingerprint_is_judged_alike_by_apply_and_heading(log, tmp_path, capsys):
    """An older extract's sidecar (no table fingerprint) is accepted by header and row count by calibrate and
    heading; apply took the table as unextracted and warned the log's mapping onto it (harmful advice)."""
    table, cal = tmp_path / "old.csv", tmp_path / "old.json"
    assert main(["extract", str(log), "--axes", "flu", "-o", str(table)]) == 0
    side = tmp_path / "old.csv.meta.json"
    data = json.loads(side.read_text())
    del data["table"]
    side.write_text(json.dumps(data))
    assert main(["calibrate", str(table), *FIT, "-o", str(cal)]) == 0
    for verb in _verbs(cal, table):
        code, err = _run(verb + ["-o", str(tmp_path / "out.csv")], capsys)
        assert code == 0 and MAPPED not in err, err
    # one row fewer: no longer this table's sidecar, for apply as for heading (the log's mapping is then warned)
    lines = table.read_text().splitlines(keepends=True)
    table.write_text("".join(lines[:-1]))
    for verb in _verbs(cal, table):
        code, err = _run(verb + ["-o", str(tmp_path / "cut.csv")], capsys)
        assert code == 0 and "pass --axes x,-y,-z" in err, err


@pytest.mark.parametrize("remapped", ["flu", {"axes": "qqq"}, {"axes": "flu", "accel_axes": 7}])
def test_a_hand_edited_sidecar_mapping_is_one_line_naming_the_sidecar(log, tmp_path, capsys, remapped):
    table, cal = tmp_path / "edited.csv", tmp_path / "c.json"
    assert main(["extract", str(log), "--axes", "flu", "-o", str(table)]) == 0
    assert main(["calibrate", str(table), *FIT, "-o", str(cal)]) == 0
    side = tmp_path / "edited.csv.meta.json"
    side.write_text(json.dumps({**json.loads(side.read_text()), "remapped": remapped}))
    for argv in (["calibrate", str(table), *FIT, "-o", str(tmp_path / "c2.json")],
                 ["heading", "--cal", str(cal), str(table), "-o", str(tmp_path / "h.csv")],
                 ["apply", str(cal), str(table), "-o", str(tmp_path / "a.csv")]):
        code, err = _run(argv, capsys)
        errors = [line for line in err.splitlines() if ": error: " in line]
        assert code == 2 and len(errors) == 1 and "edited.csv.meta.json" in errors[0] and "Traceback" not in err, err
        assert "remapped" in errors[0] and "extract the log again" in errors[0]


def test_a_copy_of_an_extracted_table_is_told_both_readings():
    """A table's calibration (its provenance's mapping the log's) on CSV readings without a sidecar (standard
    input): they may be the table's copy (its own mapping, input_axes, is then what they need) or the log's readings
    exported otherwise (the log's mapping): both are named, never only the one that maps a copy twice."""
    cal = SimpleNamespace(metadata={"input_axes": {"mag": "frd", "accel": "frd"},
                                    "provenance": {"source_format": "dataflash", "axes": {"mag": "flu"},
                                                   "extracted_table": "flu.csv"}})
    with pytest.warns(UserWarning) as said:
        require_same_axes(cal, _args(), "csv")
    (text,) = [str(w.message) for w in said]
    assert "if these are that table or a copy of it" in text and "nothing to change" in text
    assert "pass --axes flu --accel-axes flu" in text
    with pytest.warns(UserWarning) as said:
        require_same_axes(cal, _args("flu"), "csv")
    (text,) = [str(w.message) for w in said]
    assert "pass --axes frd --accel-axes frd (as it was fitted)" in text
    with warnings.catch_warnings():   # the table itself, by name: judged relative to its log, nothing to say
        warnings.simplefilter("error")
        require_same_axes(cal, _args(), extracted=EXTRACTED)


def test_a_copy_of_an_extracted_table_on_stdin_names_both_readings(log, tmp_path, capsys, monkeypatch):
    table, cal = tmp_path / "flu.csv", tmp_path / "flu.json"
    assert main(["extract", str(log), "--axes", "flu", "-o", str(table)]) == 0
    assert main(["calibrate", str(table), *FIT, "-o", str(cal)]) == 0
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(table.read_bytes())))
    code, err = _run(["apply", str(cal), "-", "-o", str(tmp_path / "out.csv")], capsys)
    assert code == 0 and "flu.csv extracted from that log" in err and "nothing to change" in err, err
