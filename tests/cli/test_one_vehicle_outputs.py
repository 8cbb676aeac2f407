"""One vehicle per output: `flight --instance all -o DIR` does not leave another log's (or an earlier run's)
instance files beside its own, and one parameter file is not written from two recordings."""

import json
import shutil

from compasscal.cli.main import main
from _support.export_helpers import make_cal
from _support.shared_data import shared_data


def test_flight_all_refuses_a_folder_holding_another_logs_files(tmp_path, capsys):
    log = shared_data("logs/px4_sitl_tagged_params.ulg")
    out = tmp_path / "cals"
    out.mkdir()
    other = make_cal(metadata={"flight": {"source": "/elsewhere/other_vehicle.bin", "format": "dataflash"}})
    other.save(out / "instance1.json")
    assert main(["flight", str(log), "--instance", "all", "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "instance1.json from another log" in err
    assert sorted(p.name for p in out.iterdir()) == ["instance1.json"]   # nothing written, nothing removed


def test_flight_all_removes_its_own_files_that_this_run_did_not_write(tmp_path, capsys):
    log = shared_data("logs/px4_sitl_tagged_params.ulg")
    out = tmp_path / "cals"
    assert main(["flight", str(log), "--instance", "all", "-o", str(out), "-q"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["instance0.json"]   # compass 1 is refused (10 samples)
    # an earlier run had written compass 1 (this log's file): it is not left looking current
    shutil.copy(out / "instance0.json", out / "instance1.json")
    assert main(["flight", str(log), "--instance", "all", "-o", str(out)]) == 0
    assert "removed instance1.json of an earlier run" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["instance0.json"]
    assert json.loads((out / "instance0.json").read_text())["flight"]["source"] == str(log)


def _export_two(tmp_path, sources, name: str) -> tuple[int, object]:
    """Export two compasses' calibrations whose files record ``sources`` as their logs into one ArduPilot file."""
    paths = []
    for i, source in enumerate(sources):
        cal = make_cal(offset=(i, 2.0, 3.0), metadata={"flight": {"format": "dataflash", "instance": i,
                                                                   "source": source}})
        paths.append(tmp_path / f"c{i}.json")
        cal.save(paths[-1])
    target = tmp_path / name
    return main(["export", *map(str, paths), "--format", "ardupilot", "--instance", "all", "-o", str(target)]), target


def test_export_refuses_calibrations_of_two_recordings_in_one_file(tmp_path, capsys):
    rc, target = _export_two(tmp_path, ("a/instance0_log.bin", "b/other_log.bin"), "mix.param")
    assert rc == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "different recordings (a/instance0_log.bin, b/other_log.bin)" in err
    assert not target.exists()


def test_export_takes_one_log_named_relatively_and_absolutely_as_one_recording(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, target = _export_two(tmp_path, ("logs/vehicle.bin", str(tmp_path / "logs" / "vehicle.bin")), "one.param")
    assert rc == 0 and target.exists()
