"""Compass health of calibrations in raw counts: a compass's drift is judged against its own earlier calibrations in
counts (in sigma), and only comparisons across units (or with other vehicles at a site) are skipped, on the page too."""

from __future__ import annotations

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


def test_counts_floor_scales_with_the_compass_field(rows):
    """0.5 uT of a mid-range (38 uT) Earth field is 1.3 %: of the paper compass's ~493-count field, 6.4 counts;
    a 3-count change (60 sigma) is below it, as 0.5 uT floors a sigma-significant change in uT."""
    tr = fleet_health(rows)[-1].trends[0]
    assert tr.drift_floor * 0.5 == pytest.approx(0.5 * 493.1 / np.sqrt(22.0 * 67.0), rel=0.01)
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
