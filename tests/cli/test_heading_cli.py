"""``compasscal heading`` end to end on simulated recordings."""

from __future__ import annotations

import argparse
import csv
import dataclasses

import numpy as np
import pytest

from compasscal.data.axes import parse_axes
from compasscal.cli import heading as heading_cli
from compasscal.core.errors import CompassCalError, InputError
from compasscal.geometry.heading import wrap180
from compasscal.io import write_table
from compasscal.simulation import simulate


def _run(argv: list[str]) -> int:
    """Run the subcommand through its own parser (the full CLI needs every other subcommand to exist)."""
    parser = argparse.ArgumentParser(prog="compasscal")
    sub = parser.add_subparsers(dest="command")
    heading_cli.register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


def _write_recording(path, rec, mag_axes=None):
    mag, accel, gyro = rec.mag, rec.accel_mps2, rec.gyro_rad_s
    if mag_axes:
        M = parse_axes(mag_axes)
        mag, accel, gyro = mag @ M, accel @ M, gyro @ M   # as a sensor with those axes logs it
    cols = {"t": rec.t_s}
    cols.update({f"m{a}": mag[:, i] for i, a in enumerate("xyz")})
    cols.update({f"a{a}": accel[:, i] for i, a in enumerate("xyz")})
    cols.update({f"g{a}": gyro[:, i] for i, a in enumerate("xyz")})
    write_table(path, cols)


def _read(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    header = rows[0]
    data = np.array([[float(c) if c else np.nan for c in r] for r in rows[1:]])
    return header, {name: data[:, i] for i, name in enumerate(header)}


@pytest.fixture()
def sim_files(tmp_path):
    from compasscal.geomag import field
    lat, lon, date = 47.4, 8.5, "2026-06-15"
    geo = field(lat, lon, 0.4, date)
    sim = simulate(1200, motion="tilt", field_strength=float(geo.total_nT) / 1000.0,
                   dip_deg=float(geo.inclination_deg), declination_deg=float(geo.declination_deg),
                   noise_std=0.05, accel_noise_mps2=0.005, seed=12)
    cal = sim.truth.calibration()
    cal = dataclasses.replace(cal, quality={"predicted_heading_error_deg": {"level": 0.2, "tilt30": 0.4}})
    cal_path = tmp_path / "cal.json"
    cal.save(cal_path)
    return sim, geo, cal_path, (lat, lon, date)


def test_cli_heading_end_to_end_true_heading(sim_files, tmp_path, capsys):
    sim, geo, cal_path, (lat, lon, date) = sim_files
    rec_path = tmp_path / "rec.csv"
    _write_recording(rec_path, sim.recording)
    out = tmp_path / "heading.csv"
    code = _run(["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT", "--lat", str(lat),
                 "--lon", str(lon), "--alt-km", "0.4", "--date", date, "-o", str(out)])
    assert code == 0
    header, cols = _read(out)
    assert header == ["t", "heading_mag_deg", "heading_true_deg", "pitch_deg", "roll_deg", "field_ratio",
                      "dip_error_deg", "disturbed", "unreliable", "heading_true_uncertainty_deg"]
    assert len(cols["t"]) == len(sim.recording)
    err = wrap180(cols["heading_true_deg"] - sim.recording.reference_heading_deg)
    assert np.sqrt(np.mean(err ** 2)) < 0.3
    err_mag = wrap180(cols["heading_mag_deg"] + float(geo.declination_deg) - sim.recording.reference_heading_deg)
    assert np.sqrt(np.mean(err_mag ** 2)) < 0.3
    assert np.all((cols["heading_mag_deg"] >= 0) & (cols["heading_mag_deg"] < 360))
    assert np.abs(np.median(cols["field_ratio"]) - 1.0) < 0.01
    assert set(np.unique(cols["disturbed"])) <= {0.0, 1.0} and cols["disturbed"].mean() < 0.01
    assert cols["unreliable"].sum() == 0
    printed = capsys.readouterr().out
    assert "samples: 1200" in printed
    assert f"{float(geo.declination_deg):+.2f}" in printed and "+-" in printed
    assert "true-heading uncertainty" in printed
    assert "disturbed samples" in printed and "(0.0 %)" in printed


def test_cli_heading_magnetic_only_and_axes(sim_files, tmp_path, capsys):
    sim, geo, cal_path, _ = sim_files
    rec_path = tmp_path / "rec_flu.csv"
    _write_recording(rec_path, sim.recording, mag_axes="flu")
    out = tmp_path / "h.csv"
    assert _run(["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT", "--axes", "flu",
                 "-o", str(out)]) == 0
    header, cols = _read(out)
    assert "heading_true_deg" not in header
    err = wrap180(cols["heading_mag_deg"] + float(geo.declination_deg) - sim.recording.reference_heading_deg)
    assert np.sqrt(np.mean(err ** 2)) < 0.3
    printed = capsys.readouterr().out
    assert "magnetic heading only" in printed
    # the same file without --axes: the convention check says what is wrong (the share of disturbed samples is
    # stated, not refused: a refusal on it refused correct indoor recordings, whose field reads low at the site)
    assert _run(["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT"]) == 0
    printed = capsys.readouterr().out
    assert "warning:" in printed and "--accel-axes" in printed


def test_cli_heading_without_accelerometer_says_level(tmp_path, capsys):
    sim = simulate(300, motion="turn", noise_std=0.0, wobble_deg=0.0, with_accel=False, with_gyro=False, seed=3)
    cal_path = tmp_path / "cal.json"
    sim.truth.calibration().save(cal_path)
    rec_path = tmp_path / "rec.csv"
    write_table(rec_path, {"t": sim.recording.t_s, **{f"m{a}": sim.recording.mag[:, i] for i, a in enumerate("xyz")}})
    out = tmp_path / "h.csv"
    assert _run(["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT", "-o", str(out)]) == 0
    assert "assumed level" in capsys.readouterr().out
    _, cols = _read(out)
    assert np.abs(wrap180(cols["heading_mag_deg"] - sim.recording.reference_heading_deg)).max() < 1e-6


def test_cli_heading_bad_options(sim_files, tmp_path):
    sim, _, cal_path, _ = sim_files
    rec_path = tmp_path / "rec.csv"
    _write_recording(rec_path, sim.recording)
    with pytest.raises(InputError, match="--lat and --lon"):
        _run(["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT", "--lat", "10"])
    with pytest.raises(InputError, match="--date"):
        _run(["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT", "--lat", "10", "--lon", "5",
              "--date", "yesterday"])
    with pytest.raises(CompassCalError):   # outside the named model's validity: FieldModelError (auto: IGRF-14)
        _run(["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT", "--lat", "10", "--lon", "5",
              "--date", "2010-05-01", "--model", "wmm2025"])
    with pytest.raises(InputError, match="left-handed"):
        _run(["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT", "--axes", "x,y,-z"])
    assert not (tmp_path / "h.csv").exists()


def test_cli_heading_through_main(sim_files, tmp_path, capsys):
    import compasscal.cli.main as main
    sim, _, cal_path, _ = sim_files
    rec_path = tmp_path / "rec.csv"
    _write_recording(rec_path, sim.recording)
    assert main.main(["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT", "--date", "2026.5",
                      "--lat", "47.4", "--lon", "8.5"]) == 0
    assert main.main(["heading", str(rec_path), "--cal", str(cal_path), "--lat", "1"]) == 2


@pytest.mark.parametrize("option, value", [("--lon", "400"), ("--lat", "-91"), ("--field-tolerance-pct", "-1"),
                                           ("--dip-tolerance-deg", "nan")])
def test_cli_heading_options_validated(sim_files, tmp_path, option, value):
    sim, _, cal_path, _ = sim_files
    rec_path = tmp_path / "rec.csv"
    _write_recording(rec_path, sim.recording)
    extra = ["--lat", "10", "--lon", "5"] if option not in ("--lat", "--lon") else \
        (["--lon", "5"] if option == "--lat" else ["--lat", "10"])
    with pytest.raises(InputError, match=option):
        _run(["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT", option, value, *extra])


def test_cli_heading_older_date_falls_back_to_igrf_as_flight_does(sim_files, tmp_path, capsys):
    """One rule for the field model (geomag.automatic_model): heading, like flight, takes WMM2025 inside its window
    and IGRF-14 for an older date, and says so; naming --model wmm2025 for such a date is still refused."""
    import json

    import compasscal.cli.main as main
    from compasscal.geomag import automatic_model, field

    sim, _, cal_path, (lat, lon, _) = sim_files
    rec_path = tmp_path / "rec.csv"
    _write_recording(rec_path, sim.recording)
    assert automatic_model("2026-06-15") == ("wmm2025", None)
    assert automatic_model(2015.5)[0] == "igrf14"
    capsys.readouterr()
    base = ["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT", "--lat", str(lat), "--lon", str(lon),
            "--alt-km", "0.4", "--date", "2015-06-01"]
    assert main.main(base + ["--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["model"] == "igrf14" and any("IGRF-14 (2015.41 is outside WMM2025's window" in n for n in doc["notes"])
    expected = field(lat, lon, 0.4, "2015-06-01", model="igrf14")
    assert doc["declination_deg"] == pytest.approx(float(expected.declination_deg), abs=1e-9)
    assert main.main(base + ["--model", "wmm2025"]) == 2
    assert "outside" in capsys.readouterr().err
