"""A fleet batch on an in-process LocalCluster: real and simulated logs, a corrupt one, resume, --force, the page."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from _support.shared_data import shared_data  # noqa: E402

from compasscal.data.calibration import Calibration  # noqa: E402
from compasscal.cli.main import main  # noqa: E402
from compasscal.fleet import FleetOptions, discover, latest, read_rows, run_fleet  # noqa: E402
from compasscal.fleet.dataset import row_calibration_path  # noqa: E402
from compasscal.simulation.flight import write_flight_csv  # noqa: E402

#: 2-minute simulated flights: long enough for the flight fit, short enough for a quick test
SIM_S = 120.0



@pytest.fixture
def fleet_logs(tmp_path):
    logs = tmp_path / "logs"
    for vehicle, seed in (("uav-a", 1), ("uav-b", 2)):
        (logs / vehicle).mkdir(parents=True)
        write_flight_csv(logs / vehicle / "flight.csv", seed=seed, duration_s=SIM_S)
    (logs / "uav-b" / "corrupt.bin").write_bytes(b"\xa3\x95 not a dataflash log" * 40)
    real = [str(shared_data("logs/arduplane_sitl_vtol.tlog")), str(shared_data("logs/arduplane_423_center_0003.bin"))]
    return logs, real


def test_discover_folder_glob_and_file(tmp_path):
    (tmp_path / "a" / "b").mkdir(parents=True)
    for name in ("a/x.BIN", "a/b/y.ulg", "a/b/z.tlog", "a/w.csv", "a/w.truth.json", "a/notes.txt"):
        (tmp_path / name).write_bytes(b"x")
    assert [p[len(str(tmp_path)) + 1:] for p in discover(tmp_path / "a")] == ["a/b/y.ulg", "a/b/z.tlog", "a/w.csv",
                                                                             "a/x.BIN"]
    assert [p[len(str(tmp_path)) + 1:] for p in discover(f"{tmp_path}/**/*.ulg")] == ["a/b/y.ulg"]
    assert discover(tmp_path / "a" / "w.csv") == [str(tmp_path / "a" / "w.csv")]
    from compasscal.core.errors import InputError
    with pytest.raises(InputError, match="no such folder, file or glob"):
        discover(tmp_path / "missing")
    with pytest.raises(InputError, match="no logs"):
        discover(f"{tmp_path}/**/*.txt")


def test_batch_rows_resume_and_force(client, fleet_logs, tmp_path, monkeypatch):
    import compasscal.fleet.tasks as tasks

    logs, real = fleet_logs
    out = tmp_path / "fleet"
    # arduplane_423 predicts 10.5 deg: above the default limit it is refused; its row is what this test reads
    opts = FleetOptions(job="flight", date=2025.5, max_heading_error_deg=20.0)
    seen = []
    run = run_fleet([str(logs), *real], str(out), opts, client=client, progress=lambda s: seen.append(s.remaining))
    assert (run.found, run.skipped, run.run, run.failed_logs) == (5, 0, 5, 1)
    assert seen[-1] == 0 and len(seen) == 5
    rows = {(r["source"].rsplit("/", 2)[-2] + "/" + r["source"].rsplit("/", 1)[-1], r["instance"]): r
            for r in read_rows(out)}
    bad = rows[("uav-b/corrupt.bin", None)]
    assert bad["status"] == "error" and "\n" not in bad["message"] and "corrupt.bin" in bad["message"]
    assert bad["vehicle"] == "uav-b" and bad["vehicle_source"] == "folder"
    sim = rows[("uav-a/flight.csv", 0)]
    assert sim["status"] == "ok" and sim["vehicle"] == "uav-a" and sim["model"].startswith("flight-")
    assert 0.99 * SIM_S < sim["duration_s"] <= SIM_S
    # the row is the calibration file beside it, and the file is a loadable compasscal calibration
    cal = Calibration.load(row_calibration_path(out, sim))
    assert cal.offset[0] == pytest.approx(sim["offset_x"]) and cal.matrix[2, 1] == pytest.approx(sim["m21"])
    assert sim["interference_x"] == pytest.approx(cal.interference["coefficients"][0])
    # the tlog has two compasses: a row each, their disagreement, the vehicle from its MAVLink system id
    tlog = [r for (name, _), r in rows.items() if name.endswith(".tlog")]
    assert sorted(r["instance"] for r in tlog) == [0, 1] and all(r["status"] == "ok" for r in tlog)
    assert all(r["vehicle"].endswith("/sysid1") and r["compass_disagreement_deg"] >= 0 for r in tlog)
    assert all(r["log_time"].startswith("2018-08-08T") for r in tlog)
    dataflash = [r for (name, _), r in rows.items() if name.endswith(".bin") and r["status"] == "ok"]
    assert dataflash and dataflash[0]["vehicle_source"] == "board serial"

    real_hash = tasks.sha256_file
    read_again = []
    monkeypatch.setattr(tasks, "sha256_file", lambda p: read_again.append(p) or real_hash(p))
    again = run_fleet([str(logs), *real], str(out), opts, client=client)
    assert (again.skipped, again.run, again.rows, again.parts) == (5, 0, 0, [])
    # unchanged files keep their sha256 (size and mtime match); the corrupt log's row has them too
    assert read_again == []
    assert len(read_rows(out)) == len(rows)

    (logs / "uav-a" / "flight2.csv").write_bytes((logs / "uav-a" / "flight.csv").read_bytes())  # same content
    forced = run_fleet([str(logs / "uav-a")], str(out), opts, client=client, force=True)
    assert (forced.found, forced.run) == (2, 1)            # identical files (one sha256) are calibrated once
    all_rows = read_rows(out)
    assert len(all_rows) == len(rows) + 1 and len(latest(all_rows)) == len(rows)


def test_calibrate_job_on_a_real_recording_and_a_flight_csv(client, fleet_logs, tmp_path):
    logs, _ = fleet_logs
    real = shared_data("real/ckexplorer_acc_mag_log.csv")
    run = run_fleet([str(logs / "uav-a"), str(real)], str(tmp_path / "out"), FleetOptions(job="calibrate"),
                    client=client)
    rows = {r["source"].rsplit("/", 1)[1]: r for r in read_rows(tmp_path / "out")}
    assert (run.found, run.failed_logs) == (2, 1)
    ok = rows[real.name]
    assert ok["status"] == "ok" and ok["job"] == "calibrate" and ok["instance"] == 0 and ok["units"] == "counts"
    assert ok["residual_kind"] == "radial (in-sample)" and ok["residual_mgauss"] is None  # counts: no mGauss
    cal = Calibration.load(row_calibration_path(tmp_path / "out", ok))
    assert cal.model == ok["model"] and cal.field_strength == pytest.approx(ok["field_strength"])
    bad = rows["flight.csv"]
    assert bad["status"] in ("refused", "error") and bad["message"] and "\n" not in bad["message"]


def test_cli_batch_and_report(fleet_logs, tmp_path, capsys):
    logs, _ = fleet_logs
    # another seed is another hard iron: to uav-a's history, its second flight's offsets jumped
    write_flight_csv(logs / "uav-a" / "flight-2.csv", seed=3, duration_s=SIM_S)
    out = tmp_path / "fleet"
    assert main(["fleet", str(logs), "--out", str(out), "--workers", "1", "--date", "2025-07-01", "--report"]) == 0
    captured = capsys.readouterr()
    text = captured.out
    # not a terminal: no bar, a progress line at the end (and at most every 10 s before it)
    assert "fleet: 3 done, 1 failed, 0 remaining, " in captured.err and "[#" not in captured.err
    assert "4 logs found, 0 already in the dataset (skipped), 4 calibrated" in text
    assert "2 vehicles, 2 need attention" in text
    assert text.index("uav-a: compass 0 (flight): offsets moved") < text.index("uav-b: flight: corrupt.bin")
    page = (out / "report" / "index.html").read_text()
    assert page.index("Needs attention") < page.index("Vehicles") and "corrupt.bin" in page
    # uav-a (first: the drift is the worse finding) has two calibrations; uav-b one, no trend to draw
    assert (out / "report" / "vehicle-0000.png").stat().st_size > 1000
    assert not (out / "report" / "vehicle-0001.png").exists()
    json.loads(next((out / "calibrations").glob("*-0-flight-*.json")).read_text())
    assert main(["fleet", "--report", str(tmp_path / "empty")]) == 2
    assert "no fleet results" in capsys.readouterr().err
    assert main(["fleet", str(logs), "--out", str(out), "--job", "calibrate", "--model", "orientation"]) == 2
    assert "not a calibrate model" in capsys.readouterr().err


def test_an_unreadable_log_is_an_error_row_and_is_retried(client, fleet_logs, tmp_path, monkeypatch):
    import compasscal.fleet.tasks as tasks

    logs, _ = fleet_logs
    real_hash = tasks.sha256_file

    def flaky(path):  # root reads any file, so the permission error is simulated (the cluster is in-process)
        if path.endswith("uav-a/flight.csv"):
            raise PermissionError(13, "Permission denied", path)
        return real_hash(path)

    monkeypatch.setattr(tasks, "sha256_file", flaky)
    out = tmp_path / "out"
    first = run_fleet([str(logs / "uav-a")], str(out), FleetOptions(date=2025.5), client=client)
    [row] = read_rows(out)
    assert (first.failed_logs, row["status"], row["sha256"]) == (1, "error", None)
    assert row["message"].startswith("PermissionError: [Errno 13] Permission denied")
    monkeypatch.setattr(tasks, "sha256_file", real_hash)
    second = run_fleet([str(logs / "uav-a")], str(out), FleetOptions(date=2025.5), client=client)
    assert (second.skipped, second.run, second.ok) == (0, 1, 1)
    assert len(read_rows(out)) == 2 and [r["status"] for r in latest(read_rows(out))] == ["ok"]
