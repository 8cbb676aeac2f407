"""Outputs checked before the work and nothing written on an error; refusals get their page; the same field-model
rule everywhere; a bad signed axis spec named (referee refd M3, M4, M5, L3, L4)."""

from __future__ import annotations

import os

import pytest

from compasscal.cli.main import main
from compasscal.core.atomic import check_output_dir
from compasscal.core.errors import InputError
from compasscal.geomag import field

needs_proc = pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux /proc")


def _err(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert err and "Traceback" not in "\n".join(err), err
    return err[-1]


# ------------------------------------------------------------------------------------------------------------- M3
@needs_proc
def test_a_report_folder_that_cannot_be_made_is_refused_before_anything():
    # os.access says yes to root in /proc, where mkdir fails: the check makes (and removes) a folder to know
    with pytest.raises(InputError, match=r"/proc/rep: cannot create a folder in /proc"):
        check_output_dir("/proc/rep")


@needs_proc
def test_flight_writes_no_calibration_when_the_report_folder_is_refused(tmp_path, capsys, monkeypatch):
    import compasscal.cli.flight as flight_cli
    monkeypatch.setattr(flight_cli, "run_flight", lambda *a, **k: pytest.fail("the log was fitted"))
    out = tmp_path / "newf.json"
    assert main(["flight", str(tmp_path / "any.ulg"), "-o", str(out), "--report", "/proc/rep"]) == 2
    assert "/proc/rep" in _err(capsys) and not out.exists()


@pytest.fixture(scope="module")
def flight_csv(tmp_path_factory):
    d = tmp_path_factory.mktemp("flight")
    assert main(["simulate", "--scenario", "flight", "-n", "6000", "--seed", "3", "-o", str(d / "fl.csv"), "-q"]) == 0
    return d / "fl.csv"


def test_flight_writes_the_report_before_the_calibration(flight_csv, tmp_path, capsys, monkeypatch):
    # as calibrate: a report that fails while it is written leaves no calibration file behind
    import compasscal.report.flight_report as flight_report

    def broken(*a, **k):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(flight_report, "write_flight_report", broken)
    out = tmp_path / "f.json"
    rc = main(["flight", str(flight_csv), "--date", "2026-06-01", "-o", str(out), "--report", str(tmp_path / "r")])
    assert rc != 0 and "No space left" in _err(capsys) and not out.exists()


# ------------------------------------------------------------------------------------------------------------- M4
def test_fleet_report_of_another_folder_is_refused_before_the_batch(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    import compasscal.cli.fleet as fleet_cli
    monkeypatch.setattr(fleet_cli, "open_client", lambda **kw: pytest.fail("a cluster was started"))
    (tmp_path / "a.csv").write_text("t,mx,my,mz\n0,1,2,3\n")
    out, rep = tmp_path / "fleetout", tmp_path / "fleetrep"
    assert main(["fleet", str(tmp_path / "a.csv"), "--out", str(out), "--report", str(rep)]) == 2
    err = _err(capsys)
    assert f"--report {rep}" in err and "--report alone" in err
    assert not out.exists() and not rep.exists()


@needs_proc
def test_fleet_page_folder_that_cannot_be_made_is_refused_before_the_batch(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    import compasscal.cli.fleet as fleet_cli
    monkeypatch.setattr(fleet_cli, "open_client", lambda **kw: pytest.fail("a cluster was started"))
    (tmp_path / "a.csv").write_text("t,mx,my,mz\n0,1,2,3\n")
    assert main(["fleet", str(tmp_path / "a.csv"), "-o", "/proc/fleet", "--report"]) == 2
    assert "cannot create a folder in /proc" in _err(capsys)


def test_fleet_takes_o_for_out(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    import compasscal.cli.fleet as fleet_cli
    from compasscal.fleet import open_client, read_rows
    client = open_client(workers=1, processes=False)
    monkeypatch.setattr(fleet_cli, "open_client", lambda **kw: client)
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "a.bin").write_bytes(b"\xa3\x95 not a dataflash log" * 40)
    # the batch runs into -o's folder (the one log is refused: exit 3, its row kept), and --report is that folder's
    assert main(["fleet", str(logs), "-o", str(tmp_path / "out"), "--report"]) == 3
    assert len(read_rows(tmp_path / "out")) == 1
    capsys.readouterr()


# ------------------------------------------------------------------------------------------------------------- M5
@pytest.fixture(scope="module")
def vehicle_plan(tmp_path_factory):
    d = tmp_path_factory.mktemp("vehicle")
    assert main(["simulate", "--scenario", "vehicle", "-o", str(d / "sim.csv"), "-q"]) == 0
    return d / "sim.plan.toml"


def test_a_refused_vehicle_writes_its_refusal_page(vehicle_plan, tmp_path, capsys):
    out, rep = tmp_path / "x.json", tmp_path / "carrep"
    rc = main(["vehicle", str(vehicle_plan), "--method", "turn-only", "--max-heading-error", "0.001", "-o", str(out),
               "--report", str(rep)])
    err = _err(capsys)
    assert rc == 3 and "predicted 1-sigma heading error" in err and f"refusal report: {rep}" in err
    assert not out.exists()
    page = (rep / "index.html").read_text()
    # calibrate's refusal page (its verdict box and coverage), of the turn the method fitted, with vehicle's steps
    assert 'data-value="refused"' in page and "predicted 1-sigma heading error" in page
    assert "sim_turn.csv" in page and "step 3 (--turn)" in page and "compasscal vehicle --help" in page
    assert "compasscal calibrate NEW-RECORDING" not in page


def test_a_refused_step_shows_that_steps_recording(vehicle_plan, tmp_path, capsys):
    from compasscal.io import write_table
    from compasscal.simulation import simulate_vehicle
    t = simulate_vehicle(seed=1, turn_deg=90.0).recordings["turn"]
    short = tmp_path / "short_turn.csv"
    write_table(short, {"t": t.t_s, "mx": t.mag[:, 0], "my": t.mag[:, 1], "mz": t.mag[:, 2],
                        "ax": t.accel_mps2[:, 0], "ay": t.accel_mps2[:, 1], "az": t.accel_mps2[:, 2]})
    rc = main(["vehicle", str(vehicle_plan), "--turn", str(short), "--report", str(tmp_path / "rep")])
    assert rc == 3 and "covers only" in _err(capsys)
    page = (tmp_path / "rep" / "index.html").read_text()
    assert "short_turn.csv" in page and "covers only" in page


# ------------------------------------------------------------------------------------------------------------- L3
def test_field_chooses_the_model_as_every_other_command(capsys):
    assert main(["field", "--lat", "41.8", "--lon", "123.4", "--date", "2023-03-01"]) == 0
    out = capsys.readouterr().out
    igrf = field(41.8, 123.4, 0.0, "2023-03-01", model="igrf14")
    assert "Geomagnetic field, IGRF-14" in out and "outside WMM2025's window 2025-2030; --model auto" in out
    assert f"{float(igrf.declination_deg):.2f} +/-" in out
    assert main(["field", "--lat", "41.8", "--lon", "123.4", "--date", "2026-03-01"]) == 0
    out = capsys.readouterr().out
    assert "Geomagnetic field, WMM2025" in out and "  model " not in out
    # a model named is that model: WMM2025 for 2023 is still refused
    assert main(["field", "--lat", "41.8", "--lon", "123.4", "--date", "2023-03-01", "--model", "wmm2025"]) == 2
    assert "WMM2025" in _err(capsys)


# ------------------------------------------------------------------------------------------------------------- L4
@pytest.mark.parametrize("argv,named", [(["--axes", "-x,-y"], "axis spec '-x,-y'"),
                                        (["--accel-axes", "-y,x"], "axis spec '-y,x'"),
                                        (["--axes", "-x"], "--axes=-x,y,z"),
                                        (["--axes", "-o", "c.json"], "--axes=-x,y,z")])
def test_a_signed_axis_spec_is_named_with_the_fix(argv, named, tmp_path, capsys):
    rec = tmp_path / "r.csv"
    rec.write_text("t,mx,my,mz\n0,1,2,3\n")
    try:   # argparse's own errors leave by SystemExit(2), the others by main's return
        code = main(["calibrate", str(rec)] + argv)
    except SystemExit as stop:
        code = stop.code
    err = _err(capsys)
    assert code == 2
    assert named in err and "expected one argument" not in err
