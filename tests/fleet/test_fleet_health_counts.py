"""Compass health of calibrations in raw counts: a compass's drift is judged against its own earlier calibrations in
counts (in sigma), and only comparisons across units (or with other vehicles at a site) are skipped, on the page too."""

from __future__ import annotations

import csv
import re
import warnings
from dataclasses import replace

import numpy as np
import pytest

from compasscal.fleet import fleet_health
from compasscal.fleet.health import site_anomalies
from compasscal.fleet.tasks import calibration_columns
from compasscal.pipeline import run_calibration
from compasscal.report.fleet_report import write_fleet_report
from compasscal.simulation import scenario

from _support.shared_data import shared_data


def _counts_rows(vehicle: str, shifts_counts: list[float]) -> list[dict]:
    """One calibrate row per simulated recording of the paper's compass (raw counts, seed k), its x offset moved
    by ``shifts_counts[k]``."""
    rows = []
    for k, shift in enumerate(shifts_counts):
        rec = scenario("paper", seed=k).recording
        rec = replace(rec, mag=rec.mag + np.array([shift, 0.0, 0.0]))
        row = calibration_columns(run_calibration(rec).calibration)
        row.update(source=f"/logs/{vehicle}/log{k}.csv", sha256=f"{vehicle}-{k}", vehicle=vehicle, instance=0,
                   job="calibrate", status="ok", message="", log_time=f"2026-01-{k + 1:02d}T10:00:00Z",
                   lat_deg=47.4, lon_deg=8.5)
        rows.append(row)
    return rows


@pytest.fixture(scope="module")
def rows() -> list[dict]:
    # the referee's case: three calibrations at the paper's offset, the newest 30 counts off in x
    return _counts_rows("jumped", [0.0, 0.0, 0.0, 30.0]) + _counts_rows("steady", [0.0, 0.0, 0.0, 0.0])


def test_offset_jump_in_counts_is_flagged_in_sigma_without_warnings(rows):
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # the counts rows once gave "All-NaN slice encountered"
        health = {v.vehicle: v for v in fleet_health(rows)}
    jumped = health["jumped"]
    assert jumped.needs_attention and [f.kind for f in jumped.findings] == ["offset drift"]
    tr = jumped.trends[0]
    assert tr.units == "counts" and tr.offset.shape == (4, 3)
    # 30 counts against sigma_new (+) the history's median sigma (each ~0.045 counts from 2000 samples at 1.5 counts
    # noise); the offsets' own scatter (~0.05 counts) is 0.2 % of the jump
    sigma = np.hypot(tr.offset_std[3, 0], np.median(tr.offset_std[:3, 0]))
    assert tr.drift_sigma[3] == pytest.approx(30.0 / sigma, rel=0.01)
    message = jumped.findings[0].message
    moved = float(re.search(r"moved ([0-9.]+) counts", message).group(1))
    assert moved == pytest.approx(30.0, abs=0.3) and "(calibrate, in counts)" in message
    # noise alone stays within the threshold's 5 sigma
    assert health["steady"].findings == [] and np.nanmax(health["steady"].trends[0].drift_sigma) < 5


def _wmm_point(height_km: float = 0.0) -> dict[str, float]:
    """The first official WMM2025 test point at ``height_km`` (the fleet rows carry no altitude)."""
    with open(shared_data("wmm/WMM2025_test_values.csv"), newline="") as handle:
        points = [{k: float(v) for k, v in row.items()}
                  for row in csv.DictReader(line for line in handle if not line.startswith("#"))]
    return next(p for p in points if p["height_km"] == height_km)


def test_counts_floor_scales_with_the_model_field_at_the_site(rows, tmp_path):
    """The floor is the same share of the compass's fitted field (the paper compass: ~493 counts) as 0.5 uT is of
    the Earth's field where it flew: NOAA's F at a WMM2025 test point (23.2 uT in the South Atlantic anomaly, 2027.5),
    not the fixed mid-range 38 uT, which is used only where the rows give no site."""
    point = _wmm_point()
    assert point["date_decyear"] == 2027.5 and point["F_nT"] == pytest.approx(23220.4, abs=0.1)
    # 2027.5 is 2 July 12:00 (365-day year); the rows' date is the day: 0.5 day of -29 nT/yr is 0.04 nT
    there = [{**r, "lat_deg": point["lat_deg"], "lon_deg": point["lon_deg"], "log_time": "2027-07-02T12:00:00Z"}
             for r in rows]
    tr = fleet_health(there)[-1].trends[0]
    f_ut, modelled = tr.reference_field
    assert modelled and f_ut == pytest.approx(point["F_nT"] / 1000.0, rel=1e-4)
    assert np.median(tr.field_strength) == pytest.approx(493.1, rel=0.01)
    assert tr.drift_floor * 0.5 == pytest.approx(0.5 * 493.1 / 23.2204, rel=0.01)   # 10.6 counts
    page = write_fleet_report(fleet_health(there), tmp_path / "site", rows=len(there)).read_text()
    assert "the model's field intensity at its logs' sites" in page and "2 of 2 compass(es)" in page
    assert "mid-range" not in page
    # no site in the rows: the mid-range field, 38.4 uT (the geometric middle of WMM's 22-67 uT), and the page says so
    nowhere = [{**r, "lat_deg": None, "lon_deg": None} for r in rows]
    tr = fleet_health(nowhere)[-1].trends[0]
    assert tr.reference_field == (pytest.approx(38.39, abs=0.01), False)
    assert tr.drift_floor * 0.5 == pytest.approx(0.5 * 493.1 / 38.39, rel=0.01)   # 6.4 counts
    page = write_fleet_report(fleet_health(nowhere), tmp_path / "none", rows=len(nowhere)).read_text()
    assert "a mid-range 38.4 uT Earth field (no site in the rows: 2 of 2 compass(es))" in page


def test_counts_floor_keeps_a_small_change_below_it(rows):
    """At the rows' site (47.4 N, 8.5 E: ~48 uT) the floor for 0.5 uT is ~5 counts: a 3-count change (60 sigma) is
    below it, as 0.5 uT floors a sigma-significant change in uT."""
    assert fleet_health(rows)[-1].trends[0].drift_floor * 0.5 > 3.0
    small = _counts_rows("small", [0.0, 0.0, 0.0, 3.0])
    (health,) = fleet_health(small)
    assert health.trends[0].drift_sigma[3] > 40 and health.findings == []


def test_counts_and_physical_units_are_separate_histories(rows, tmp_path):
    # the same compass, recalibrated in uT after a scale was set: its uT row is not compared with the counts
    ut_row = {**rows[3], "units": "uT", "offset_x": 1.9, "offset_std_x": 0.005, "offset_std_y": 0.005,
              "offset_std_z": 0.005, "field_strength": 49.3, "sha256": "jumped-uT",
              "log_time": "2026-01-09T10:00:00Z", "source": "/logs/jumped/log9.csv"}
    mixed = rows[:3] + [ut_row]
    (health,) = fleet_health(mixed)
    assert [(tr.units, len(tr.source)) for tr in health.trends] == [("mGauss", 1), ("counts", 3)]
    assert health.findings == []      # nothing to compare either with
    # site anomalies compare physical field strengths only: the counts rows are neither in the median nor flagged
    site = [{**r, "vehicle": f"v{k}", "sha256": f"s{k}"} for k, r in enumerate(rows)]
    assert site_anomalies(site) == []
    page = write_fleet_report(fleet_health(rows), tmp_path / "page", rows=len(rows)).read_text()
    assert "except calibrations in counts" in page and "never compared with calibrations in another unit" in page
    assert "<th>units</th>" in page and "<td>counts</td>" in page
