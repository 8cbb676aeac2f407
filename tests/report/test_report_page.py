import base64
import json
import re

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.io.csv import write_table
from compasscal.report import (Figure, Section, html_page, num, report_metrics, table, write_calibration_report,
                               write_page)
from compasscal.report.figures import MAX_POINTS, decimate, new_figure, to_png
from compasscal.report.page import fmt
from compasscal.simulation import scenario

from _support.report_pages import parse_page, png_stats

FIGURES = ("components", "horizontal", "heading", "clouds", "coverage", "residual")


def expected_figures(run) -> tuple[str, ...]:
    """The figures that apply: Fig. 6 (heading) only for a constant-rate level turn or with a reference heading."""
    hd = report_metrics(run)["heading"]
    applies = hd["turn"]["applicable"] or hd["reference"] is not None
    return tuple(f for f in FIGURES if f != "heading" or applies)


def _check_report(run, directory):
    page = write_calibration_report(run, directory)
    assert page == directory / "index.html"
    figures = expected_figures(run)
    names = sorted(p.name for p in directory.iterdir())
    assert names == sorted([f"{f}.png" for f in figures] + ["index.html", "report_metrics.json"]), names
    for f in figures:
        size, std = png_stats(directory / f"{f}.png")
        assert size[0] >= 600 and size[1] >= 350, (f, size)
        assert std > 10, f"{f}.png looks blank (grey std {std:.1f})"
    doc = parse_page(page)
    # self-contained: every image embedded and identical to the PNG beside the page, no scripts, no remote links
    assert len(doc.images) == len(figures)
    on_disk = {(directory / f"{f}.png").read_bytes() for f in figures}
    for src in doc.images:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]) in on_disk
    assert doc.scripts == 0
    assert all(href.startswith("#") or href.startswith("data:") for _, href in doc.links), doc.links
    assert not re.search(r"https?://", page.read_text(encoding="utf-8"))
    # the numbers on the page are those of the calibration file, at the printed precision
    cal = run.calibration.to_dict()
    values = doc.values

    def shown(key):
        return values[key]["text"].split()[0]

    for i, axis in enumerate("xyz"):
        assert shown(f"offset_{axis}") == fmt(cal["offset"][i])
        assert float(values[f"offset_{axis}"]["value"]) == cal["offset"][i]
        for j in range(3):
            assert shown(f"matrix_{i}_{j}") == fmt(cal["matrix"][i][j])
            assert float(values[f"matrix_{i}_{j}"]["value"]) == cal["matrix"][i][j]
    assert shown("field_strength") == fmt(cal["field_strength"])
    q = cal["quality"]
    assert shown("field_scatter_pct") == fmt(q.get("field_scatter_pct"), 4)
    assert shown("noise_std") == fmt(q.get("noise_std"), 4)
    assert shown("condition_number") == fmt(q.get("condition_number"), 4)
    assert shown("predicted_heading_error_level") == fmt((q.get("predicted_heading_error_deg") or {}).get("level"), 3)
    if run.calibration.covariance is not None:
        std = np.sqrt(np.diag(np.asarray(cal["covariance"])))
        for i, axis in enumerate("xyz"):
            assert shown(f"offset_std_{axis}") == fmt(std[i], 3)
        assert shown("matrix_std_1_2") == fmt(std[3 + 5], 3)
    assert int(values["warnings_count"]["value"]) == len(cal["warnings"])
    for i, w in enumerate(cal["warnings"]):
        assert values[f"warning_{i}"]["text"] == w
    for name, c in (q.get("candidates") or {}).items():
        assert shown(f"candidate_{name}_bic") == fmt(c["bic"], 7)
    # the report metrics: page == json file == report_metrics(run)
    metrics = json.loads((directory / "report_metrics.json").read_text())
    s = metrics["horizontal"]["model_section"]
    assert shown("section_before_flattening") == fmt(s["flattening"], 4)
    assert shown("section_before_eccentricity") == fmt(s["eccentricity"], 4)
    if metrics["horizontal"]["after"] is not None:
        assert shown("horizontal_after_flattening") == fmt(metrics["horizontal"]["after"]["flattening"], 4)
    if metrics["heading"]["turn"]["applicable"]:
        assert shown("turn_after_rms_deg") == fmt(metrics["heading"]["turn"]["after"]["rms_deg"], 4)
    else:  # no figure or table row under a caption saying it is not meaningful
        assert "turn_after_rms_deg" not in values
        assert "not meaningful" not in page.read_text(encoding="utf-8")
    # the verdict box comes first and states the predicted heading error
    assert values["verdict"]["value"] == "accepted"
    text = page.read_text(encoding="utf-8")
    assert text.index('data-key="verdict"') < text.index("<nav>")
    pred = q.get("predicted_heading_error_deg") or {}
    if pred.get("level") is not None:
        assert f"{fmt(pred['level'], 2)} deg level" in values["verdict_headline"]["text"]
    assert "compasscal export cal.json --format ardupilot" in values["next_steps"]["text"]
    # atomic writes leave no temporary files behind
    assert not list(directory.glob(".*.tmp"))
    return page, doc, metrics


def test_report_simulated_paper(paper_run, tmp_path):
    page, doc, metrics = _check_report(paper_run, tmp_path / "paper")
    text = page.read_text(encoding="utf-8")
    assert "flattening 1-b/a" in text and "eccentricity" in text
    assert doc.values["reference_after_rms_deg"]["text"]
    assert metrics["horizontal"]["before"]["flattening"] == pytest.approx(0.0645, abs=0.003)


def test_report_real_ckexplorer(ck_run, tmp_path):
    _check_report(ck_run, tmp_path / "ck")


def test_report_real_qmc5883l(tomi_run, tmp_path):
    page, doc, metrics = _check_report(tomi_run, tmp_path / "tomi")
    # strongly distorted sensor: the raw horizontal ellipse is far from a circle, the calibrated one close to it
    h = metrics["horizontal"]
    assert h["model_section"]["flattening"] > 0.2
    assert h["after"]["flattening"] < 0.05


def test_report_turn_with_reference_override(turn_run, tmp_path):
    ref = np.asarray(turn_run.recording.reference_heading_deg)
    with pytest.raises(ValueError):
        write_calibration_report(turn_run, tmp_path / "bad", reference_heading_deg=ref[:-1])
    page, doc, metrics = _check_report(turn_run, tmp_path / "turn")
    assert metrics["heading"]["turn"]["applicable"]
    # a reference 10 deg off everywhere: the mean offset changes, the residual does not
    page2 = write_calibration_report(turn_run, tmp_path / "turn2", reference_heading_deg=(ref + 10) % 360)
    m2 = json.loads((page2.parent / "report_metrics.json").read_text())
    a1, a2 = metrics["heading"]["reference"]["after"], m2["heading"]["reference"]["after"]
    assert a2["mean_offset_deg"] == pytest.approx(a1["mean_offset_deg"] - 10, abs=1e-6)
    assert a2["rms_deg"] == pytest.approx(a1["rms_deg"], abs=1e-9)


def test_missing_orientations_are_named(tmp_path):
    from compasscal.pipeline import run_calibration
    from compasscal.simulation import simulate
    # a half-sphere-ish recording: tilts up to 70 deg, the sensor never upside down
    run = run_calibration(simulate(4000, motion="tilt", max_tilt_deg=70, seed=2).recording, model="full",
                          use_accel=False, max_heading_error_deg=10)
    page = write_calibration_report(run, tmp_path / "tilt")
    missing = run.calibration.quality["missing_field_directions"] + run.calibration.quality["missing_attitudes"]
    assert missing
    text = page.read_text(encoding="utf-8")
    for name in missing:
        assert name in text


def test_plots_decimate_but_fits_do_not():
    idx = decimate(1_000_000)
    assert idx.size == MAX_POINTS and idx[0] == 0 and idx[-1] == 999_999
    assert np.all(np.diff(idx) >= 49) and np.all(np.diff(idx) <= 51)
    assert decimate(100).tolist() == list(range(100))


def test_html_page_is_reusable(tmp_path):
    fig = new_figure(4, 3)
    ax = fig.subplots()
    ax.plot([0, 1, 2], [1, 0, 1])
    ax.set_title("z offset")
    png = to_png(fig)
    sections = [Section("Vehicle result", table([["offset z", num(41.0, "offset_z")]], ["what", "value"],
                                                cells_are_html=True), [Figure("zoff", png, "Z offset")]),
                Section("Notes <raw>", "<p>plain</p>")]
    html = html_page("Vehicle & report", sections)
    assert "<title>Vehicle &amp; report</title>" in html
    assert "Notes &lt;raw&gt;" in html
    assert 'data-key="offset_z" data-value="41.0">41<' in html
    assert "data:image/png;base64," + base64.b64encode(png).decode() in html
    path = write_page(tmp_path / "veh", "Vehicle report", sections)
    assert path.read_text(encoding="utf-8").count("<figure") == 1
    assert (tmp_path / "veh" / "zoff.png").read_bytes() == png
    with pytest.raises(ValueError):
        write_page(tmp_path / "dup", "x", [Section("a", "", [Figure("f", png)]), Section("b", "", [Figure("f", png)])])


def test_cli_report(tmp_path, capsys):
    sim = scenario("paper", n=1500, seed=5)
    rec = sim.recording
    csv = tmp_path / "paper.csv"
    write_table(csv, {"t": rec.t_s, "mx": rec.mag[:, 0], "my": rec.mag[:, 1], "mz": rec.mag[:, 2]})
    rc = main(["calibrate", str(csv), "--units", "counts", "--report", str(tmp_path / "rep")])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert (tmp_path / "rep" / "index.html").exists()
    assert "report written to" in out


def test_fast_cell_counts_match_quality(rng):
    from compasscal.quality import figures as quality
    from compasscal.report.figures import cell_counts
    d = rng.normal(size=(20_000, 3)) * [1, 2, 0.5]
    d[5] = np.nan
    assert np.array_equal(cell_counts(d), quality.cell_counts(d))
