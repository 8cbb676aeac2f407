"""What the reports tell at a glance: the verdict box, the refusal report, figures left out when they do not apply,
coverage titles that agree with their marks, angles broken at their wraps, distinguishable heading traces and the
time axis of a recording without time stamps."""

from __future__ import annotations

import dataclasses
import re
import shlex

import numpy as np
import pytest

from compasscal.quality import figures as quality
from compasscal.cli.main import main
from compasscal.heading.table import compute_heading
from compasscal.io import write_table
from compasscal.report import write_heading_report, write_refusal_report
from compasscal.report.figures import break_at_wraps, coverage_title, x_axis
from compasscal.report.heading_report import attitude_plot, heading_plot
from compasscal.report.refusal_report import refusal_coverage
from compasscal.simulation import scenario, simulate

from _support.report_pages import parse_page, png_stats


def _write_csv(path, rec, *, with_time=True, with_accel=True):
    cols = {"t": rec.t_s} if with_time else {}
    cols.update({f"m{a}": rec.mag[:, i] for i, a in enumerate("xyz")})
    if with_accel:
        cols.update({f"a{a}": rec.accel_mps2[:, i] for i, a in enumerate("xyz")})
    write_table(path, cols)
    return path


def _figure_names(directory):
    return sorted(p.stem for p in directory.glob("*.png"))


# ------------------------------------------------------------------------------------------------ refusal
def test_refused_calibration_still_writes_a_report_and_exits_3(tmp_path, capsys):
    rec = scenario("turn", seed=4).recording          # a level turn: no fit can determine Z
    csv = _write_csv(tmp_path / "turn.csv", rec)
    out, cal = tmp_path / "rep", tmp_path / "cal.json"
    rc = main(["calibrate", str(csv), "--units", "uT", "-o", str(cal), "--report", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3
    assert len(err) == 1 and err[0].startswith("compasscal calibrate: error: coverage too poor"), err
    assert str(out / "index.html") in err[0]
    assert not cal.exists()
    # the coverage map and the raw components; nothing that needs a calibration
    assert _figure_names(out) == ["components", "coverage"]
    for name in ("components", "coverage"):
        size, std = png_stats(out / f"{name}.png")
        assert size[0] >= 600 and std > 10, name
    doc = parse_page(out / "index.html")
    v = doc.values
    assert v["verdict"]["value"] == "refused"
    assert v["verdict_headline"]["text"].startswith("coverage too poor")
    # the orientations to record are those the coverage lacks, computed independently of the page
    cleaned, cov = refusal_coverage(rec)
    assert cov.missing_attitudes and "upside down" in cov.missing_attitudes
    assert v["record_attitudes"]["text"] == ", ".join(cov.missing_attitudes)
    assert float(v["attitude_coverage_pct"]["value"]) == pytest.approx(100 * cov.gravity_fraction)
    assert float(v["field_coverage_pct"]["value"]) == pytest.approx(100 * cov.field_fraction)
    assert v["x_axis"]["text"] == "time (s)"
    assert "compasscal calibrate NEW-RECORDING" in v["next_steps"]["text"]


def test_refusal_without_report_writes_nothing(tmp_path, capsys):
    csv = _write_csv(tmp_path / "turn.csv", scenario("turn", seed=4).recording)
    assert main(["calibrate", str(csv), "--units", "uT", "-o", str(tmp_path / "cal.json")]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refusal report" not in err[0]
    assert list(tmp_path.iterdir()) == [csv]


def test_refusal_report_centres_the_raw_cloud(tmp_path):
    # a hard iron four times the field: raw readings all point one way, centred ones cover the sphere
    sim = simulate(1500, motion="sphere", noise_std=0.2, seed=8)
    rec = dataclasses.replace(sim.recording, mag=sim.recording.mag + np.array([200.0, -150.0, 120.0]),
                              accel_mps2=None)
    _, cov = refusal_coverage(rec)
    assert cov.field_fraction > 0.9 and cov.gravity_fraction is None
    assert quality.coverage(rec.mag).field_fraction < 0.2
    page = write_refusal_report(rec, "a reason", tmp_path / "r")
    v = parse_page(page).values
    assert v["verdict"]["value"] == "refused" and v["verdict_headline"]["text"] == "a reason"
    assert "record_attitudes" not in v          # no accelerometer: no attitudes to ask for
    assert "no missing region" in v["next_steps"]["text"]


# ------------------------------------------------------------------------------------------------ accepted
def test_accepted_verdict_names_the_saved_calibration(tmp_path, capsys):
    rec = scenario("paper", n=1500, seed=5).recording
    csv = _write_csv(tmp_path / "paper.csv", rec, with_time=False)
    cal = tmp_path / "my cal.json"
    assert main(["calibrate", str(csv), "--units", "counts", "-o", str(cal), "--report", str(tmp_path / "rep")]) == 0
    capsys.readouterr()
    v = parse_page(tmp_path / "rep" / "index.html").values
    assert v["verdict"]["value"] == "accepted"
    # raw counts: the autopilots need the sensor's scale, so the command asks for it
    assert (f"compasscal export {shlex.quote(str(cal))} --format ardupilot --counts-per-gauss LSB_PER_GAUSS"
            in v["next_steps"]["text"])
    # no time stamps in the CSV: the traces are drawn against the sample number, labelled so
    assert v["x_axis"]["text"] == "sample"


def test_heading_figure_left_out_without_turn_or_reference(tmp_path, capsys):
    rec = scenario("paper", n=1500, seed=5).recording
    csv = _write_csv(tmp_path / "paper.csv", rec)      # no reference heading column
    assert main(["calibrate", str(csv), "--units", "counts", "--report", str(tmp_path / "rep")]) == 0
    capsys.readouterr()
    assert "heading" not in _figure_names(tmp_path / "rep")
    text = (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")
    assert 'id="fig-heading"' not in text and "not meaningful" not in text
    v = parse_page(tmp_path / "rep" / "index.html").values
    assert "Fig. 6" in v["left_out"]["text"]
    assert v["x_axis"]["text"] == "time (s)"


def test_suggested_export_commands_work(tmp_path, capsys, monkeypatch):
    """A compass mounted 5 deg off: the nearest orientation entry would cost more than 1 deg of heading, so the
    verdict's commands ask for the exact rotation, and each works as printed."""
    csv = tmp_path / "tilted.csv"
    assert main(["simulate", "--motion", "sphere", "-n", "1500", "--misalignment", "5", "--seed", "3",
                 "-o", str(csv)]) == 0
    cal = tmp_path / "cal.json"
    assert main(["calibrate", str(csv), "-o", str(cal), "--report", str(tmp_path / "rep")]) == 0
    steps = parse_page(tmp_path / "rep" / "index.html").values["next_steps"]["text"]
    commands = re.findall(r"compasscal export [^\n]*?-o compass\.params?", steps)
    assert len(commands) == 2 and all("--rotation custom" in c for c in commands), steps
    assert main(["export", str(cal), "--format", "ardupilot", "-o", str(tmp_path / "plain.param")]) == 3
    monkeypatch.chdir(tmp_path)            # the commands write compass.param(s) where they run
    for command in commands:
        assert main(shlex.split(command)[1:]) == 0, command
    capsys.readouterr()


# ------------------------------------------------------------------------------------------------ figure parts
def test_x_axis_without_time_stamps_is_the_sample():
    assert x_axis(None, 4)[1] == "sample"
    assert x_axis(np.array([0.0, np.nan, 2.0, 3.0]), 4)[1] == "sample"   # a partial clock is no clock
    assert x_axis(np.arange(3.0), 4)[1] == "sample"                       # not this recording's
    x, label = x_axis(np.array([0.0, 0.1, 0.2]), 3)
    assert label == "time (s)" and x.tolist() == [0.0, 0.1, 0.2]


def test_break_at_wraps():
    x = np.arange(6.0)
    y = np.array([170.0, 178.0, -179.0, -170.0, -175.0, 179.0])
    bx, by = break_at_wraps(x, y)
    assert np.isnan(by).sum() == 2 and np.isnan(bx).sum() == 2
    finite = by[np.isfinite(by)]
    assert finite.tolist() == y.tolist()
    segments = np.split(by, np.flatnonzero(np.isnan(by)))
    assert all(np.all(np.abs(np.diff(s[np.isfinite(s)])) < 180) for s in segments)


def test_coverage_title_counts_its_marks():
    counts = np.zeros(quality.COVERAGE_CELLS, dtype=int)
    counts[:93] = 5                       # seven empty cells, no whole region missing
    title = coverage_title("field", counts, [])
    assert "93 of 100 cells covered (93%), 7 empty (x)" in title and "no whole region missing" in title
    title = coverage_title("field", np.zeros(100, dtype=int), ["+z", "-z"])
    assert "0 of 100 cells covered" in title and "100 empty (x)" in title and "missing regions: +z, -z" in title


@pytest.fixture(scope="module")
def tumble():
    """Every attitude (roll through +-180 deg), with location: magnetic and true heading."""
    sim = simulate(1200, motion="sphere", noise_std=0.05, seed=11)
    table = compute_heading(sim.recording, sim.truth.calibration(), lat_deg=47.4, lon_deg=8.5, date="2026-06-15",
                            check=False)
    return sim, table


def test_roll_wrapping_is_not_drawn_as_bars(tumble):
    _, table = tumble
    assert np.nanmax(table.roll_deg) > 170 and np.nanmin(table.roll_deg) < -170
    roll = [ln for ln in attitude_plot(table).axes[0].get_lines() if ln.get_label().startswith("roll")][0]
    y = np.asarray(roll.get_ydata(), dtype=float)
    assert np.isnan(y).any()
    consecutive = np.abs(np.diff(y))
    assert np.nanmax(consecutive) < 180


def test_magnetic_and_true_heading_are_distinguishable(tumble):
    _, table = tumble
    ax = heading_plot(table).axes[0]
    lines = {ln.get_label().split(" ")[0]: ln for ln in ax.get_lines()}
    mag, true = lines["magnetic"], lines["true"]
    assert mag.get_color() != true.get_color() and mag.get_linestyle() != true.get_linestyle()
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "magnetic heading" in legend and any(t.startswith("true heading") for t in legend)
    y = np.asarray(true.get_ydata(), dtype=float)
    assert np.nanmax(np.abs(np.diff(y))) < 180      # broken at 0/360 too


def test_heading_report_without_accelerometer_or_time_stamps(tumble, tmp_path):
    sim, _ = tumble
    rec = dataclasses.replace(sim.recording, accel_mps2=None, gyro_rad_s=None, t_s=None, reference_heading_deg=None)
    table = compute_heading(rec, sim.truth.calibration(), check=False)
    page = write_heading_report(table, rec, sim.truth.calibration(), tmp_path / "h")
    # pitch and roll are assumed zero without an accelerometer: that figure is left out
    assert _figure_names(tmp_path / "h") == ["disturbance", "heading"]
    assert parse_page(page).values["x_axis"]["text"] == "sample"
