"""Every command that calibrates readings mapped with --axes records the mapping as calibrate does: ``input_axes``
and the provenance (``data.input_record``), so that heading / apply refuse the readings read without it and export
knows the mounting (a referee's vehicle, live and fleet files with --axes flu recorded neither, or input_axes only).
And live's Save never overwrites the recording it replays."""

from __future__ import annotations

import json

import pytest

from compasscal.cli.common import add_signal_range
from compasscal.cli.main import main
from compasscal.data.axes import parse_axes
from compasscal.data.calibration import Calibration
from compasscal.data.provenance import recording_fingerprint
from compasscal.io.csv import write_table
from compasscal.live import LineParser, LiveOptions, LiveSession, make_source, parse_source, sources
from compasscal.live.lines import Samples
from compasscal.live.session import LiveState
from compasscal.simulation import simulate, simulate_vehicle
from _support.live_server import serve

FLU = {"mag": "flu", "accel": "flu"}
REFUSAL = "fitted to readings mapped with --axes flu --accel-axes flu"


def _write_in_flu(path, rec) -> str:
    """A simulated (body FRD) recording written in a sensor's FLU axes: --axes flu maps it back (its own inverse)."""
    m = parse_axes("flu")
    mag, accel, gyro = rec.mag @ m.T, rec.accel_mps2 @ m.T, rec.gyro_rad_s @ m.T
    write_table(path, {"t": rec.t_s, "mx": mag[:, 0], "my": mag[:, 1], "mz": mag[:, 2], "ax": accel[:, 0],
                       "ay": accel[:, 1], "az": accel[:, 2], "gx": gyro[:, 0], "gy": gyro[:, 1], "gz": gyro[:, 2]},
                precision=12)
    return str(path)


@pytest.fixture(scope="module")
def flu_sphere(tmp_path_factory):
    """(the FLU CSV of a full rotation, calibrate's file of it with --axes flu --units uT)."""
    folder = tmp_path_factory.mktemp("flu")
    csv = _write_in_flu(folder / "sphere.csv", simulate(1500, motion="sphere", noise_std=0.3, seed=7).recording)
    cal = folder / "calibrate.json"
    assert main(["calibrate", csv, "--axes", "flu", "--units", "uT", "-o", str(cal), "-q"]) == 0
    return csv, json.loads(cal.read_text())


def _refused_without_axes(cal_path: str, csv: str, tmp_path, capsys, units: tuple[str, ...] = ()) -> None:
    """heading and apply without --axes on ``csv`` exit 2 with the one-line mapping error, writing nothing; with
    --axes flu the mapping is not what stops them."""
    for name, argv in (("apply", ["apply", cal_path, csv]), ("heading", ["heading", "--cal", cal_path, csv])):
        out = tmp_path / f"{name}.csv"
        capsys.readouterr()
        assert main(argv + [*units, "-o", str(out)]) == 2, name
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and REFUSAL in err and "pass --axes flu" in err, (name, err)
        assert not out.exists()
        main(argv + [*units, "--axes", "flu", "-o", str(out)])
        assert REFUSAL not in capsys.readouterr().err, name


def test_calibrates_own_file_is_the_reference(flu_sphere, tmp_path, capsys):
    csv, ref = flu_sphere
    assert ref["input_axes"] == FLU and ref["provenance"]["axes"] == FLU
    assert ref["provenance"]["source_format"] == "csv" and ref["provenance"]["fingerprint"]["size_bytes"] > 0


def test_live_replay_save_records_the_mapping_as_calibrate(flu_sphere, tmp_path, capsys):
    csv, ref = flu_sphere
    out = tmp_path / "live.json"
    # as ``compasscal live --source replay:CSV --axes flu --units uT -o live.json`` builds its session
    options = LiveOptions(mag_axes="flu", output=str(out), signal_range=add_signal_range)
    session = LiveSession(lambda sink: make_source(parse_source(f"replay:{csv}"), sink, speed=200.0, units="uT"),
                          options)
    for served in serve(session):
        served.wait_for(lambda s: s["state"] == "good" and s["source"]["finished"]
                        and s["samples_fitted"] == s["samples"], what="good on every sample")
        status, body = served.request("/api/save", "POST")
        assert status == 200 and body["saved"] is True
    saved = json.loads(out.read_text())
    assert saved["input_axes"] == ref["input_axes"] and saved["provenance"] == ref["provenance"]
    _refused_without_axes(str(out), csv, tmp_path, capsys, ("--units", "uT"))


def test_live_stream_save_records_the_mapping(flu_sphere, tmp_path, capsys):
    """A source with no file (udp here, its socket never opened): the stream's provenance, with the mapping, of
    format "stream", which apply and heading judge as a CSV's: the same sensor's CSV read without --axes flu is
    refused (source_format "other" let it through, a review found)."""
    rec = simulate(1500, motion="sphere", noise_std=0.3, seed=7).recording
    m = parse_axes("flu")
    session = LiveSession(lambda sink: sources.UdpSource(sink, "127.0.0.1:9", LineParser(units="uT")),
                          LiveOptions(mag_axes="flu", refit_worker=False, output=str(tmp_path / "udp.json")))
    session.ingest(Samples(rec.mag @ m.T, rec.accel_mps2 @ m.T, rec.gyro_rad_s @ m.T, "uT"))
    session.refit()
    assert session.view.state == LiveState.GOOD, session.view.verdict
    saved = json.loads(open(session.save()).read())
    assert saved["input_axes"] == FLU and saved["provenance"]["axes"] == FLU
    assert saved["provenance"]["source_format"] == "stream" and "fingerprint" not in saved["provenance"]
    _refused_without_axes(session.save(), flu_sphere[0], tmp_path, capsys, ("--units", "uT"))


def test_fleet_calibrate_records_the_mapping_as_calibrate(flu_sphere, tmp_path, capsys):
    from compasscal.fleet import read_rows
    from compasscal.fleet.dataset import row_calibration_path

    csv, ref = flu_sphere
    out = tmp_path / "fleet"
    assert main(["fleet", csv, "--out", str(out), "--job", "calibrate", "--axes", "flu", "--units", "uT",
                 "--workers", "1"]) == 0
    (row,) = read_rows(out)
    assert row["status"] == "ok"
    path = row_calibration_path(out, row)
    saved = json.loads(path.read_text())
    assert saved["input_axes"] == ref["input_axes"] and saved["provenance"] == ref["provenance"]
    assert Calibration.load(path).model == ref["model"]
    _refused_without_axes(str(path), csv, tmp_path, capsys, ("--units", "uT"))


def test_vehicle_records_the_mapping_of_the_mounted_compass(tmp_path, capsys):
    sim = simulate_vehicle(seed=3, n_bench=800, n_turn=800, n_level=100)
    parts = {part: _write_in_flu(tmp_path / f"{part}.csv", sim.recordings[part])
             for part in ("bench", "bench_level", "turn", "vehicle_level")}
    out = tmp_path / "vehicle.json"
    assert main(["vehicle", *(a for part, p in parts.items() for a in (f"--{part.replace('_', '-')}", p)),
                 "--axes", "flu", "-o", str(out), "-q"]) == 0
    saved = json.loads(out.read_text())
    assert saved["input_axes"] == FLU and saved["provenance"]["axes"] == FLU
    # the provenance is the turn's (the mounted compass, whose firmware applies the calibration), not the bench's
    assert saved["provenance"]["source_format"] == "csv"
    assert saved["provenance"]["fingerprint"] == recording_fingerprint(parts["turn"]) != \
        recording_fingerprint(parts["bench"])
    _refused_without_axes(str(out), parts["turn"], tmp_path, capsys)


def test_live_refuses_to_save_over_the_replayed_recording(flu_sphere, tmp_path, capsys):
    csv, _ = flu_sphere
    before = open(csv, "rb").read()
    capsys.readouterr()
    assert main(["live", "--source", f"replay:{csv}", "-o", csv, "--no-browser", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "would destroy the input" in err
    assert open(csv, "rb").read() == before
