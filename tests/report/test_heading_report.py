"""The heading report (``compasscal heading --report DIR``): figures, numbers read back from the page, CLI path."""

from __future__ import annotations

import base64
import dataclasses
import math
import re

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.heading.table import compute_heading
from compasscal.io import write_table
from compasscal.report import write_heading_report
from compasscal.report.heading_report import heading_report_numbers
from compasscal.report.page import fmt
from compasscal.simulation import simulate

from _support.report_pages import parse_page, png_stats

LAT, LON, DATE = 47.4, 8.5, "2026-06-15"
FIGURES_WITH_REFERENCE = ("heading", "attitude", "disturbance", "reference")


@pytest.fixture(scope="module")
def case():
    from compasscal.geomag import field
    geo = field(LAT, LON, 0.4, DATE)
    sim = simulate(1500, motion="tilt", field_strength=float(geo.total_nT) / 1000.0,
                   dip_deg=float(geo.inclination_deg), declination_deg=float(geo.declination_deg),
                   noise_std=0.05, accel_noise_mps2=0.005, seed=21)
    rec = sim.recording
    # a disturbance: 100 samples with an extra 8 uT along body x (flagged by the field ratio and the dip)
    mag = rec.mag.copy()
    mag[600:700, 0] += 8.0
    rec = dataclasses.replace(rec, mag=mag)
    cal = dataclasses.replace(sim.truth.calibration(),
                              quality={"predicted_heading_error_deg": {"level": 0.2, "tilt30": 0.4}})
    return sim, geo, rec, cal


def _figures_ok(directory, names):
    for f in names:
        size, std = png_stats(directory / f"{f}.png")
        assert size[0] >= 600 and size[1] >= 300, (f, size)
        assert std > 10, f"{f}.png looks blank (grey std {std:.1f})"


def _page_is_self_contained(page, directory, names):
    doc = parse_page(page)
    assert len(doc.images) == len(names)
    on_disk = {(directory / f"{f}.png").read_bytes() for f in names}
    for src in doc.images:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]) in on_disk
    assert doc.scripts == 0
    assert all(href.startswith("#") or href.startswith("data:") for _, href in doc.links), doc.links
    assert not re.search(r"https?://", page.read_text(encoding="utf-8"))
    return doc


def test_heading_report_numbers_figures_and_self_contained(case, tmp_path):
    sim, geo, rec, cal = case
    table = compute_heading(rec, cal, lat_deg=LAT, lon_deg=LON, alt_km=0.4, date=DATE)
    out = tmp_path / "rep"
    page = write_heading_report(table, rec, cal, out)
    assert page == out / "index.html"
    assert sorted(p.name for p in out.iterdir()) == sorted([f"{f}.png" for f in FIGURES_WITH_REFERENCE]
                                                           + ["index.html"])
    _figures_ok(out, FIGURES_WITH_REFERENCE)
    doc = _page_is_self_contained(page, out, FIGURES_WITH_REFERENCE)
    v = doc.values

    def shown(key):
        return v[key]["text"].split()[0]

    # the page's numbers are the computed ones (full precision in data-value, printed at the page's precision)
    assert float(v["declination_deg"]["value"]) == table.declination_deg
    assert shown("declination_deg") == fmt(table.declination_deg, 4)
    assert float(v["declination_deg"]["value"]) == pytest.approx(float(geo.declination_deg), abs=1e-9)
    assert float(v["declination_uncertainty_deg"]["value"]) == table.declination_uncertainty_deg
    assert float(v["heading_true_uncertainty_deg"]["value"]) == table.heading_true_uncertainty_summary_deg
    assert shown("heading_true_uncertainty_deg") == fmt(table.heading_true_uncertainty_summary_deg, 3)
    assert float(v["disturbed_pct"]["value"]) == 100.0 * table.disturbed_fraction
    assert float(v["unreliable_pct"]["value"]) == 100.0 * table.unreliable_fraction
    assert int(shown("disturbed_samples")) == int(table.disturbed.sum())
    assert int(shown("samples")) == len(rec)
    # the injected disturbance is found, and the undisturbed rest is not flagged
    assert table.disturbed[600:700].mean() > 0.9
    assert 5.0 < float(v["disturbed_pct"]["value"]) < 8.0
    # the reference deviation is heading_true - reference (the sim's yaw), mean removed; recomputed independently
    d = (table.heading_true_deg - rec.reference_heading_deg + 180.0) % 360.0 - 180.0
    off = math.degrees(math.atan2(np.mean(np.sin(np.radians(d))), np.mean(np.cos(np.radians(d)))))
    r = (d - off + 180.0) % 360.0 - 180.0
    assert float(v["reference_rms_deg"]["value"]) == pytest.approx(np.sqrt(np.mean(r ** 2)), rel=1e-9)
    assert float(v["reference_max_deg"]["value"]) == pytest.approx(np.max(np.abs(r)), rel=1e-9)
    # every number of heading_report_numbers is on the page with the same value
    for key, value in heading_report_numbers(table, rec).items():
        if value is None:
            continue
        assert key in v, key
        assert float(v[key]["value"]) == pytest.approx(value, rel=1e-12), key
    assert "No warnings" in page.read_text(encoding="utf-8")


def test_heading_report_magnetic_only_warnings_and_no_reference(case, tmp_path):
    sim, _, rec, cal = case
    # an FLU accelerometer read as FRD: the convention check warns; no location -> magnetic only; no reference
    flipped = dataclasses.replace(rec, accel_mps2=rec.accel_mps2 * np.array([1.0, -1.0, -1.0]),
                                  reference_heading_deg=None)
    table = compute_heading(flipped, cal)
    assert table.heading_true_deg is None and table.warnings
    out = tmp_path / "rep2"
    page = write_heading_report(table, flipped, cal, out)
    names = ("heading", "attitude", "disturbance")
    assert sorted(p.name for p in out.iterdir()) == sorted([f"{f}.png" for f in names] + ["index.html"])
    _figures_ok(out, names)
    doc = _page_is_self_contained(page, out, names)
    assert doc.values["declination_deg"]["text"].split()[0] == "n/a"
    assert "reference_rms_deg" not in doc.values
    text = page.read_text(encoding="utf-8")
    assert text.count('class="warning"') == len(table.warnings)
    assert "--accel-axes flu" in text


def test_heading_report_rejects_other_recording(case, tmp_path):
    _, _, rec, cal = case
    table = compute_heading(rec, cal)
    with pytest.raises(ValueError, match="samples"):
        write_heading_report(table, rec.select(np.arange(10)), cal, tmp_path / "x")


def test_cli_heading_report_through_main(case, tmp_path, capsys):
    sim, _, rec, cal = case
    cal_path = tmp_path / "cal.json"
    cal.save(cal_path)
    rec_path = tmp_path / "rec.csv"
    cols = {"t": rec.t_s}
    cols.update({f"m{a}": rec.mag[:, i] for i, a in enumerate("xyz")})
    cols.update({f"a{a}": rec.accel_mps2[:, i] for i, a in enumerate("xyz")})
    cols["heading_deg"] = rec.reference_heading_deg
    write_table(rec_path, cols)
    out = tmp_path / "report"
    assert main(["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT", "--lat", str(LAT),
                 "--lon", str(LON), "--alt-km", "0.4", "--date", DATE, "--report", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"report written to {out / 'index.html'}" in printed
    _figures_ok(out, FIGURES_WITH_REFERENCE)
    doc = _page_is_self_contained(out / "index.html", out, FIGURES_WITH_REFERENCE)
    # the printed summary and the page agree
    dec = float(doc.values["declination_deg"]["value"])
    assert f"{dec:+.2f}" in printed
    pct = float(doc.values["disturbed_pct"]["value"])
    assert f"({pct:.1f} %)" in printed
    assert float(doc.values["reference_rms_deg"]["value"]) < 3.0   # includes the 100 disturbed samples
    # a bad option fails before any report is written
    bad = tmp_path / "bad"
    assert main(["heading", str(rec_path), "--cal", str(cal_path), "--lat", "1", "--report", str(bad)]) == 2
    assert not bad.exists()


def test_heading_report_opens_with_the_verdict_box(case, tmp_path):
    _, _, rec, cal = case
    table = compute_heading(rec, cal, lat_deg=LAT, lon_deg=LON, alt_km=0.4, date=DATE)
    page = write_heading_report(table, rec, cal, tmp_path / "rep", calibration_path="my cal.json").read_text()
    box = page[page.index('data-key="verdict"'):page.index("<nav>")]
    assert "% disturbed" in box and "true = magnetic + declination" in box
    assert "offsets (" in box and "predicted heading error 0.2 deg level, 0.4 deg at 30 deg tilt" in box
    assert "compasscal export &#x27;my cal.json&#x27; --format ardupilot" in box
