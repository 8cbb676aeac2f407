"""The bad-input sweep: every command that reads a recording, a calibration or writes a file, on each malformed input
a user makes, by name (the fuzz suite in tests/fuzz draws damage at random; this states each case and its outcome).

Each case runs in-process through ``compasscal.cli.main.main`` with ``fuzz_harness.run_case``, which checks the
promises every run keeps (no exception, no traceback, nothing written or left half-written on a failure, no
temporary left, inputs unchanged, stdout empty on a failure). On top of that this checks the outcome stated here:
the exit code (2 bad input, 3 the data do not support the calibration, 0 success), the one ``error:`` line on
stderr (warnings and ``note:`` lines may stand beside it) with a phrase naming the problem, and no numpy or
library warning text leaking through (a warning that names nothing the user can act on).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from _support.shared_data import shared_data

from compasscal.cli.main import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fuzz"))
from fuzz_harness import describe, run_case  # noqa: E402

SITE = ["--lat", "47.4", "--lon", "8.5", "--date", "2025-06-01"]
#: what numpy prints when arithmetic meets NaN/inf: a warning that names no file, column or fix
LEAKS = ("encountered in", "All-NaN slice", "Mean of empty slice", "Degrees of freedom <= 0")
RECORDING_COMMANDS = ("calibrate", "apply", "heading", "vehicle", "flight", "extract")


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A good recording, its calibration, a vehicle turn and a one-minute flight, made once."""
    from compasscal.simulation.flight import write_flight_csv

    folder = tmp_path_factory.mktemp("sweep-base")
    files = {"rec": folder / "rec.csv", "cal": folder / "cal.json", "veh": folder / "veh.csv",
             "flight": folder / "flight.csv"}
    assert main(["simulate", "--scenario", "paper", "-n", "300", "--seed", "11", "-o", str(files["rec"]), "-q"]) == 0
    assert main(["calibrate", str(files["rec"]), "-o", str(files["cal"]), "-q"]) == 0
    assert main(["simulate", "--scenario", "vehicle", "-n", "300", "--seed", "3", "-o", str(files["veh"]), "-q"]) == 0
    files["turn"] = folder / "veh_turn.csv"
    assert files["turn"].is_file(), sorted(p.name for p in folder.iterdir())
    write_flight_csv(files["flight"], seed=5, duration_s=60.0)
    return files


def argv_for(command: str, recording: Path, out: Path, base: dict) -> list[str]:
    return {"calibrate": ["calibrate", str(recording), "-o", str(out)],
            "apply": ["apply", str(base["cal"]), str(recording), "-o", str(out)],
            "heading": ["heading", str(recording), "--cal", str(base["cal"]), *SITE, "-o", str(out)],
            "vehicle": ["vehicle", "--turn", str(recording), "--method", "turn-only", *SITE, "-o", str(out)],
            "flight": ["flight", str(recording), "--date", "2025-06-01", "-o", str(out)],
            "extract": ["extract", str(recording), "-o", str(out)]}[command]


def source_text(command: str, base: dict) -> str:
    """The good recording a command's damaged inputs are made from: a flight for flight, a turn for vehicle."""
    return base["flight" if command == "flight" else "turn" if command == "vehicle" else "rec"].read_text()


def outcome_ok(outcome, argv, code: int, phrase: str | None) -> None:
    what = describe(outcome, argv)
    assert outcome.exception is None and not outcome.violations, what
    assert outcome.code == code, what
    lines = outcome.stderr.strip().splitlines()
    assert not [line for line in lines if any(leak in line for leak in LEAKS)], what
    errors = [line for line in lines if ": error: " in line]
    others = [line for line in lines if ": error: " not in line and ": warning: " not in line
              and not line.startswith("note:")]
    if code:
        assert len(errors) == 1 and not others, what
        assert phrase is None or phrase in errors[0], what
    else:
        assert not errors, what


def run(argv, folder: Path, inputs: list[Path], outputs: list[Path]):
    return run_case(argv, folder, [p for p in inputs if p.is_file()], outputs, time_limit_s=60.0)


def outputs_of(command: str, out: Path) -> list[Path]:
    return [out, out.with_name(out.name + ".meta.json")] if command == "extract" else [out]


# ---------------------------------------------------------------------------------------------- damaged CSV text
def _rows(text: str) -> tuple[str, list[str]]:
    lines = text.splitlines()
    return lines[0], lines[1:]


def _set(row: str, index: int, value: str) -> str:
    cells = row.split(",")
    cells[index] = value
    return ",".join(cells)


def _table(header: str, rows: list[str]) -> str:
    return "\n".join([header, *rows]) + "\n"


def damage(kind: str, text: str) -> str | bytes:
    """The recording ``text`` damaged as ``kind`` (column 0 is the time, column 1 the magnetometer's x)."""
    header, rows = _rows(text)
    if kind == "empty":
        return ""
    if kind == "header_only":
        return header + "\n"
    if kind == "one_row":
        return _table(header, rows[:1])
    if kind == "non_numeric":
        return _table(header, rows[:5] + [_set(rows[5], 1, "abc")] + rows[6:])
    if kind == "nan_rows":
        return _table(header, [_set(r, 1, "nan") if i % 40 == 7 else r for i, r in enumerate(rows)])
    if kind == "inf_rows":
        return _table(header, [_set(r, 1, "inf" if i % 80 == 7 else "-inf") if i % 40 == 7 else r
                               for i, r in enumerate(rows)])
    if kind == "mag_column_all_nan":
        return _table(header, [_set(r, 1, "nan") for r in rows])
    if kind == "time_all_equal":
        return _table(header, [_set(r, 0, "5.0") for r in rows])
    if kind == "time_decreasing":
        return _table(header, rows[::-1])
    if kind == "time_two_rows_swapped":   # a logger's late row: data rows 101 and 102 (file rows 102, 103)
        return _table(header, rows[:100] + [rows[101], rows[100]] + rows[102:])
    if kind == "time_restarts":   # two recordings joined, the second's clock from its own start
        half = len(rows) // 2
        t0 = float(rows[half].split(",")[0]) - float(rows[0].split(",")[0])
        return _table(header, rows[:half] + [_set(r, 0, repr(float(r.split(",")[0]) - t0)) for r in rows[half:]])
    if kind == "identical_rows":
        return _table(header, [rows[0]] * len(rows))
    if kind == "two_columns":
        return "\n".join(",".join(line.split(",")[:2]) for line in [header, *rows]) + "\n"
    if kind == "binary":
        return bytes(range(256)) * 8
    if kind == "units_row":   # a logger's second header line
        return _table(header, [",".join("uT" if "_uT" in h or h.startswith("m") else "-" for h in header.split(","))]
                      + rows)
    if kind == "decimal_comma":   # a spreadsheet's export in a locale that writes 1,5
        return "\n".join(line.replace(",", ";").replace(".", ",") for line in [header, *rows]) + "\n"
    raise AssertionError(kind)


#: (exit code, phrase of the error line) per damage, with the commands whose outcome differs
EVERY = {"empty": (2, "the file is empty"), "header_only": (2, "header but no data rows"),
         "non_numeric": (2, "'abc' is not a number"), "mag_column_all_nan": (2, "has no number in any of its"),
         "two_columns": (2, "no magnetometer columns found"), "binary": (2, "looks like a binary file"),
         "units_row": (2, "is not a number (a row of units or names under the header? delete it"),
         "decimal_comma": (2, "is not a number (a decimal comma: write the numbers with a '.' decimal point)"),
         # rows out of time order: refused by every command, at the first row whose time is below the one before
         # (data/recording.require_time_order: the gyro is integrated between rows, so the order is the motion's)
         "time_decreasing": (2, "time goes backwards at row 3 "), "time_two_rows_swapped": (2, "at row 103 "),
         "time_restarts": (2, "time goes backwards at row "),
         "one_row": (0, None), "nan_rows": (0, None), "inf_rows": (0, None), "time_all_equal": (0, None),
         "identical_rows": (0, None)}
BY_COMMAND = {
    # the readings, fine; the turn's half-circle or a lone row cannot calibrate: exit 3, says what to record
    ("calibrate", "one_row"): (3, "only 1 usable samples"), ("vehicle", "one_row"): (3, "only 1 usable samples"),
    ("calibrate", "identical_rows"): (3, "only 0 usable samples"),
    ("vehicle", "identical_rows"): (3, "only 0 usable samples"),
    # apply streams a plain CSV block by block: the whole-file check is the magnitude check's
    ("apply", "mag_column_all_nan"): (2, "no row has a magnetometer reading that is a number"),
    # the attitude is interpolated to the magnetometer by time: a flight CSV needs time stamps in order
    ("flight", "one_row"): (2, "time column 't' has one row"),
    ("flight", "time_all_equal"): (2, "time column 't' has one value in every row"),
    ("flight", "identical_rows"): (2, "time column 't' has one value in every row"),
}


@pytest.mark.parametrize("kind", list(EVERY))
@pytest.mark.parametrize("command", RECORDING_COMMANDS)
def test_damaged_csv(command, kind, base, tmp_path):
    data = damage(kind, source_text(command, base))
    recording = tmp_path / "rec.csv"
    recording.write_bytes(data if isinstance(data, bytes) else data.encode())
    out = tmp_path / "out.x"
    argv = argv_for(command, recording, out, base)
    outcome = run(argv, tmp_path, [recording, base["cal"]], outputs_of(command, out))
    outcome_ok(outcome, argv, *BY_COMMAND.get((command, kind), EVERY[kind]))


def test_rows_out_of_time_order_are_named_with_the_fix_in_a_streamed_apply_too(base, tmp_path, monkeypatch):
    """The first decreasing time stamp is named by its file row and both times, with the fix; where apply streams a
    CSV block by block the check runs across the blocks."""
    from compasscal.core.errors import InputError
    from compasscal.data.calibration import Calibration
    from compasscal.io.calibrated_csv import write_calibrated_csv

    header, rows = _rows(base["rec"].read_text())
    recording = tmp_path / "rec.csv"
    recording.write_text(_table(header, rows[:148] + [rows[149], rows[148]] + rows[150:]))
    t = [float(r.split(",")[0]) for r in rows[148:150]]
    expected = (f"{recording}: time goes backwards at row 151 (t {t[1]:.9g} s, then {t[0]:.9g} s): sort the rows by "
                "time, or split recordings joined into one file")
    cal = Calibration.load(base["cal"])

    def whole():   # the streamed read must not fall back to reading the file whole
        raise AssertionError("read whole")
    # 64-byte blocks after the first 50 rows (the units are decided on those): about a row each, so the swapped
    # pair lies in two blocks; then the file in one block
    from compasscal.io import csv_stream
    monkeypatch.setattr(csv_stream, "FIRST_ROWS", 50)
    for block_bytes, read_whole in ((64, whole), (None, None)):
        with pytest.raises(InputError) as err:
            write_calibrated_csv(cal, recording, tmp_path / "out.csv", block_bytes=block_bytes, read_whole=read_whole)
        assert str(err.value) == expected and not (tmp_path / "out.csv").exists()


def test_rows_with_inf_are_calibrated_as_empty_rows(base, tmp_path):
    """apply: a reading of +-inf is no reading: its row is written empty and counted, like a NaN row."""
    import numpy as np

    recording = tmp_path / "rec.csv"
    recording.write_text(damage("inf_rows", base["rec"].read_text()))
    out = tmp_path / "a.csv"
    outcome = run(["apply", str(base["cal"]), str(recording), "-o", str(out)], tmp_path, [recording], [out])
    assert outcome.code == 0 and "8 rows with missing readings kept as empty" in outcome.stdout, outcome.stdout
    table = np.genfromtxt(out, delimiter=",", names=True)
    bad = np.arange(table.shape[0]) % 40 == 7
    mag = np.column_stack([table["mx"], table["my"], table["mz"]])
    assert np.isnan(mag[bad]).all() and np.isfinite(mag[~bad]).all()


def test_two_columns_of_one_name_are_named_in_a_warning(base, tmp_path):
    header, rows = _rows(base["rec"].read_text())
    recording = tmp_path / "rec.csv"
    name = header.split(",")[1]
    recording.write_text(_table(f"{header},{name}", [f"{r},0" for r in rows]))
    out = tmp_path / "c.json"
    argv = ["calibrate", str(recording), "-o", str(out)]
    outcome = run(argv, tmp_path, [recording], [out])
    outcome_ok(outcome, argv, 0, None)
    assert f"columns '{name}', '{name}' have one name: reading the first (column 2)" in outcome.stderr


# ---------------------------------------------------------------------------------------------- options
#: an option's words from the recording's magnetometer column names (x, y, z), and the phrase of its error
OPTIONS = {"columns_unknown": (lambda x, y, z: ["--columns", "a,b,c"], "not in header"),
           "columns_two": (lambda x, y, z: ["--columns", f"{x},{y}"], "--columns takes 3"),
           "columns_repeated": (lambda x, y, z: ["--columns", f"{x},{x},{z}"], "more than once"),
           "columns_time_as_axis": (lambda x, y, z: ["--columns", f"t,{y},{z}"], "the time column, as a sensor axis"),
           "units_nonsense": (lambda x, y, z: ["--units", "furlongs"], "unknown field unit 'furlongs'"),
           "units_empty": (lambda x, y, z: ["--units", ""], "unknown field unit ''"),
           "axes_repeated": (lambda x, y, z: ["--axes", "x,x,z"], "must appear exactly once")}


@pytest.mark.parametrize("option", list(OPTIONS))
@pytest.mark.parametrize("command", ("calibrate", "apply", "heading", "vehicle", "extract"))
def test_bad_input_options(command, option, base, tmp_path):
    words, phrase = OPTIONS[option]
    recording = base["turn" if command == "vehicle" else "rec"]
    header = recording.read_text().split("\n", 1)[0].split(",")
    assert header[0] == "t", header
    out = tmp_path / "out.x"
    argv = argv_for(command, recording, out, base) + words(*header[1:4])
    outcome_ok(run(argv, tmp_path, [recording, base["cal"]], outputs_of(command, out)), argv, 2, phrase)


# ---------------------------------------------------------------------------------------------- logs
def _truncated(name: str, size: int = 1024):
    def make(folder: Path) -> Path:
        path = folder / f"truncated{Path(name).suffix}"
        path.write_bytes(shared_data(f"logs/{name}").read_bytes()[:size])
        return path
    return make


def _random(suffix: str):
    def make(folder: Path) -> Path:
        import numpy as np

        path = folder / f"random{suffix}"
        path.write_bytes(np.random.default_rng(7).bytes(4096))
        return path
    return make


def _folder(folder: Path) -> Path:
    (folder / "a_folder").mkdir()
    return folder / "a_folder"


LOGS = {"truncated_ulog": (_truncated("px4_sample.ulg"), (2, "topics); the file is also truncated")),
        "truncated_dataflash": (_truncated("arduplane_423_center_0003.bin"), (2, "UNIT); the file is also truncated")),
        # the first kB holds one RAW_IMU: read, and judged as one sample
        "truncated_tlog": (_truncated("arduplane_sitl_vtol.tlog"), (0, None)),
        "random_ulg": (_random(".ulg"), (2, "not a PX4 ULog")),
        "random_bin": (_random(".bin"), (2, "not an ArduPilot DataFlash log")),
        "random_tlog": (_random(".tlog"), (2, "not a MAVLink telemetry log")),
        "random_bag": (_random(".bag"), (2, "not a ROS 1 bag")),
        "random_db3": (_random(".db3"), (2, "not a ROS 2 bag")),
        "random_mcap": (_random(".mcap"), (2, "not a ROS 2 bag")),
        "directory": (_folder, (2, "is a directory but not a ROS 2 bag")),
        "missing": (lambda folder: folder / "no_such.csv", (2, "no such file"))}
LOG_BY_COMMAND = {("calibrate", "truncated_tlog"): (3, "only 1 usable samples"),
                  ("vehicle", "truncated_tlog"): (3, "only 1 usable samples"),
                  ("flight", "truncated_tlog"): (3, "no attitude in the log"),
                  # the calibration of the paper's compass is in raw counts, the tlog's readings in mgauss
                  ("apply", "truncated_tlog"): (2, "the recording is in mgauss but the calibration in counts"),
                  ("heading", "truncated_tlog"): (2, "the recording is in mgauss but the calibration in counts")}


@pytest.mark.parametrize("kind", list(LOGS))
@pytest.mark.parametrize("command", RECORDING_COMMANDS)
def test_damaged_or_missing_log(command, kind, base, tmp_path):
    make, expected = LOGS[kind]
    recording = make(tmp_path)
    out = tmp_path / "out.x"
    argv = argv_for(command, recording, out, base)
    outcome = run(argv, tmp_path, [recording, base["cal"]], outputs_of(command, out))
    outcome_ok(outcome, argv, *LOG_BY_COMMAND.get((command, kind), expected))


# ---------------------------------------------------------------------------------------------- calibration files
def _every_number_nan(value):
    if isinstance(value, dict):
        return {k: _every_number_nan(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_every_number_nan(v) for v in value]
    return float("nan") if isinstance(value, float) else value


def calibration_file(kind: str, good: dict, text: str) -> str:
    def changed(**values) -> str:
        return json.dumps({**good, **values})

    return {"truncated": text[: len(text) // 2], "empty": "", "a_list": "[1, 2, 3]",
            "other_schema": json.dumps({"format": "other/9", "x": 1}), "a_recording": "t,mx,my,mz\n0,1,2,3\n",
            "nan_offset": changed(offset=[float("nan"), 0.0, 0.0]),
            "nan_everywhere": json.dumps(_every_number_nan(good)),
            "matrix_2x2": changed(matrix=[[1, 0], [0, 1]]),
            "singular": changed(matrix=[[1, 0, 0], [0, 1, 0], [0, 0, 0]]),
            "negative_field": changed(field_strength=-1), "unknown_units": changed(units="furlongs"),
            "string_offset": changed(offset=["a", "b", "c"])}[kind]


CALIBRATIONS = {"truncated": "not a JSON calibration file", "empty": "not a JSON calibration file",
                "a_list": "a JSON object is expected", "other_schema": "expected 'compasscal/1'",
                "a_recording": "not a JSON calibration file", "nan_offset": "offset[0] = nan is not a finite number",
                "nan_everywhere": "is not a finite number", "matrix_2x2": "matrix 3 rows of 3",
                "singular": "determinant <= 0", "negative_field": "field_strength must be positive",
                "unknown_units": "unknown units 'furlongs'", "string_offset": "it must be a number",
                "directory": "is a directory, not a calibration file", "missing": "no such calibration file"}


@pytest.mark.parametrize("kind", list(CALIBRATIONS))
@pytest.mark.parametrize("command", ("apply", "heading", "export"))
def test_damaged_calibration_file(command, kind, base, tmp_path):
    cal = tmp_path / "cal.json"
    if kind == "directory":
        cal.mkdir()
    elif kind != "missing":
        text = base["cal"].read_text()
        cal.write_text(calibration_file(kind, json.loads(text), text))
    out = tmp_path / "out.x"
    rec = str(base["rec"])
    argv = {"apply": ["apply", str(cal), rec, "-o", str(out)],
            "heading": ["heading", rec, "--cal", str(cal), *SITE, "-o", str(out)],
            "export": ["export", str(cal), "--format", "ardupilot", "-o", str(out)]}[command]
    outcome_ok(run(argv, tmp_path, [cal, base["rec"]], [out]), argv, 2, CALIBRATIONS[kind])


# ---------------------------------------------------------------------------------------------- outputs
WRITERS = RECORDING_COMMANDS + ("export", "simulate")


def writer_argv(command: str, out: Path, base: dict) -> list[str]:
    if command == "export":
        return ["export", str(base["cal"]), "--format", "ardupilot", "-o", str(out)]
    if command == "simulate":
        return ["simulate", "-n", "50", "-o", str(out)]
    recording = base["flight" if command == "flight" else "rec"]
    return argv_for(command, recording, out, base)


@pytest.mark.parametrize("where", ["missing_folder", "parent_is_a_file", "a_folder"])
@pytest.mark.parametrize("command", WRITERS)
def test_output_that_cannot_be_written(command, where, base, tmp_path):
    out = {"missing_folder": tmp_path / "no_such_folder" / "out.x",
           "parent_is_a_file": tmp_path / "plain_file" / "out.x", "a_folder": tmp_path / "folder"}[where]
    (tmp_path / "plain_file").write_text("x")
    (tmp_path / "folder").mkdir()
    argv = writer_argv(command, out, base)
    phrase = {"missing_folder": "does not exist", "parent_is_a_file": "cannot be written",
              "a_folder": "is a directory"}[where]
    outcome_ok(run(argv, tmp_path, [base["rec"], base["cal"], base["flight"]], []), argv, 2, phrase)
    assert (tmp_path / "plain_file").read_text() == "x" and not any((tmp_path / "folder").iterdir())


@pytest.mark.parametrize("command", ("vehicle", "flight"))
def test_output_equal_to_the_input(command, base, tmp_path):
    """(the other commands: tests/cli/test_output_safety.py)"""
    recording = tmp_path / "in.csv"
    recording.write_bytes(base["flight" if command == "flight" else "turn"].read_bytes())
    argv = argv_for(command, recording, recording, base)
    outcome_ok(run(argv, tmp_path, [recording], []), argv, 2, "is also an input")


@pytest.mark.parametrize("command", WRITERS)
def test_a_failure_leaves_the_previous_output_intact(command, base, tmp_path):
    """An output from an earlier run stays as it was when the new run fails on its input."""
    previous = b"an earlier run's output\n"
    out = tmp_path / "out.x"
    out.write_bytes(previous)
    broken = tmp_path / ("broken.json" if command == "export" else "broken.csv")
    if command == "export":
        broken.write_text(base["cal"].read_text()[:100])
        argv = ["export", str(broken), "--format", "ardupilot", "-o", str(out)]
    elif command == "simulate":
        broken.write_text("")
        argv = ["simulate", "-n", "0", "-o", str(out)]
    else:
        broken.write_text(damage("non_numeric", source_text(command, base)))
        argv = argv_for(command, broken, out, base)
    outcome = run(argv, tmp_path, [broken, base["cal"]], [])
    assert outcome.code == 2 and outcome.exception is None and not outcome.violations, describe(outcome, argv)
    assert out.read_bytes() == previous
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([out.name, broken.name])


# ---------------------------------------------------------------------------------------------- live and fleet
LIVE = {"unknown_kind": (lambda t, b: ["--source", "nonsense"], "unknown kind 'nonsense'"),
        "replay_missing": (lambda t, b: ["--source", f"replay:{t / 'no_such.csv'}"], "no such file"),
        "replay_folder": (lambda t, b: ["--source", f"replay:{_folder(t)}"], "is a directory but not a ROS 2 bag"),
        "replay_random_ulg": (lambda t, b: ["--source", f"replay:{_random('.ulg')(t)}"], "not a PX4 ULog"),
        "replay_mag_column_all_nan": (lambda t, b: ["--source", f"replay:{_damaged(t, b, 'mag_column_all_nan')}"],
                                      "has no number in any of its"),
        "replay_empty": (lambda t, b: ["--source", f"replay:{_damaged(t, b, 'empty')}"], "the file is empty"),
        "replay_time_decreasing": (lambda t, b: ["--source", f"replay:{_damaged(t, b, 'time_decreasing')}"],
                                   "time goes backwards at row 3 "),
        "replay_negative_speed": (lambda t, b: ["--source", f"replay:{b['rec']}", "--speed=-1"],
                                  "--speed must be a positive number"),
        "speed_without_replay": (lambda t, b: ["--source", "stdin", "--speed", "2"],
                                 "--speed applies only to --source replay:FILE, not to stdin"),
        "udp_port": (lambda t, b: ["--source", "udp:127.0.0.1:notaport"], "expected udp:HOST:PORT"),
        "page_port": (lambda t, b: ["--source", "stdin", "--port", "99999"], "--port 99999"),
        "buffer": (lambda t, b: ["--source", "stdin", "--buffer", "0"], "--buffer 0"),
        "output_folder_missing": (lambda t, b: ["--source", "stdin", "-o", str(t / "no_such" / "c.json")],
                                  "does not exist")}


def _damaged(folder: Path, base: dict, kind: str) -> Path:
    path = folder / f"{kind}.csv"
    path.write_text(damage(kind, base["rec"].read_text()))
    return path


@pytest.mark.parametrize("case", list(LIVE))
def test_live_refuses_before_it_starts(case, base, tmp_path):
    words, phrase = LIVE[case]
    argv = ["live", "--no-browser", *words(tmp_path, base)]
    outcome_ok(run(argv, tmp_path, [base["rec"]], []), argv, 2, phrase)


FLEET = {"missing": (lambda t, b: [str(t / "no_such"), "--out", str(t / "out")], "no such folder, file or glob"),
         "no_logs": (lambda t, b: [str(_folder(t)), "--out", str(t / "out")], "no logs"),
         "out_is_a_file": (lambda t, b: [str(b["rec"]), "--out", str(b["rec"])], "is a file, not a folder"),
         "no_out": (lambda t, b: [str(b["rec"])], "give --out DIR"),
         "workers": (lambda t, b: [str(b["rec"]), "--out", str(t / "out"), "--workers", "0"], "--workers"),
         "report_of_nothing": (lambda t, b: ["--report", str(_folder(t))], "no fleet results")}


@pytest.mark.parametrize("case", list(FLEET))
def test_fleet_refuses_before_a_cluster_starts(case, base, tmp_path):
    """Each is said before a Dask cluster is started (no 'dashboard:' line, within a second or so)."""
    words, phrase = FLEET[case]
    argv = ["fleet", *words(tmp_path, base)]
    outcome = run(argv, tmp_path, [base["rec"]], [])
    outcome_ok(outcome, argv, 2, phrase)
    assert "dashboard:" not in outcome.stderr and not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------- standard input
@pytest.mark.parametrize("kind", ["binary", "header_only", "non_numeric", "mag_column_all_nan", "time_decreasing"])
@pytest.mark.parametrize("command", ("calibrate", "apply", "heading", "extract"))
def test_standard_input_is_named_as_such(command, kind, base, tmp_path, monkeypatch):
    """'-': the error names standard input, not the private temporary copy the readers were given."""
    import io

    data = damage(kind, base["rec"].read_text())
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data if isinstance(data, bytes) else data.encode())))
    out = tmp_path / "out.x"
    argv = argv_for(command, Path("-"), out, base)
    outcome = run(argv, tmp_path, [], outputs_of(command, out))
    streamed = command == "apply" and kind == "mag_column_all_nan"   # said of the rows, no file named
    outcome_ok(outcome, argv, 2, "error: no row has a magnetometer reading" if streamed else
               "error: '-' (standard input): ")
    assert "compasscal-stdin-" not in outcome.stderr


@pytest.mark.parametrize("which", ["turn", "flight"])
def test_a_recording_given_as_the_vehicle_plan(which, base, tmp_path):
    """`compasscal vehicle turn.csv`: the recording goes with --turn (was 'not a valid TOML plan (Expected ...)')."""
    out = tmp_path / "v.json"
    argv = ["vehicle", str(base[which]), "-o", str(out)]
    outcome_ok(run(argv, tmp_path, [base[which]], [out]), argv, 2,
               f"a recording, not a TOML plan: give it as --turn {base[which]}")


def test_an_unbounded_number_option_names_no_infinite_bound(base, tmp_path):
    """--alt-km has no range of its own (the field model judges it): 'a finite number', not '>= -inf'."""
    out = tmp_path / "h.csv"
    argv = ["heading", str(base["rec"]), "--cal", str(base["cal"]), *SITE, "--alt-km=nan", "-o", str(out)]
    outcome = run(argv, tmp_path, [base["rec"]], [out])
    outcome_ok(outcome, argv, 2, "--alt-km nan: expected a finite number km above the WGS84 ellipsoid")
    assert "inf" not in outcome.stderr.replace("--alt-km nan", "")


@pytest.mark.parametrize("command", ("calibrate", "heading", "flight", "vehicle"))
def test_output_file_and_report_folder_of_one_name(command, base, tmp_path):
    """-o X --report X: refused before anything is written (the report folder was made, then -o refused as a
    directory, exit 2 with the folder left behind)."""
    out = tmp_path / "out.x"
    recording = base["flight" if command == "flight" else "turn" if command == "vehicle" else "rec"]
    argv = argv_for(command, recording, out, base) + ["--report", str(out)]
    outcome = run(argv, tmp_path, [recording], [out])
    outcome_ok(outcome, argv, 2, "is both the output file and the report folder")
    assert not out.exists()
