"""Compass health on synthetic dataset rows: every finding fires on its own fault and stays quiet on noise."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.fleet import fleet_health, latest
from compasscal.fleet.health import HealthThresholds, site_anomalies

SIGMA_UT = 0.05  # each fit's offset sigma


def _row(vehicle: str, k: int, offset_ut, *, job="flight", instance=0, interference=(0.02, 0.01, 0.05),
         interference_std=0.002, field_ut=50.0, residual_mg=3.0, disagreement=None, status="ok",
         site=(47.4, 8.5), sha=None):
    row = {"source": f"/logs/{vehicle}/{k:03d}.bin", "sha256": sha or f"{vehicle}-{k}-{instance}",
           "vehicle": vehicle, "instance": instance, "job": job, "status": status, "message": "",
           "log_time": f"2026-01-{k + 1:02d}T10:00:00Z", "run_at": "2026-02-01T00:00:00.000000+00:00",
           "units": "uT", "field_strength": field_ut, "residual_mgauss": residual_mg,
           "compass_disagreement_deg": disagreement, "lat_deg": site[0], "lon_deg": site[1],
           "interference_signal": "current"}
    for a, o, c in zip("xyz", offset_ut, interference):
        row.update({f"offset_{a}": o, f"offset_std_{a}": SIGMA_UT, f"interference_{a}": c,
                    f"interference_std_{a}": interference_std})
    return row


def _history(vehicle: str, n: int, rng, **kw):
    base = np.array([12.0, -30.0, 5.0])
    return [_row(vehicle, k, base + rng.normal(0, SIGMA_UT, 3), **kw) for k in range(n)]


def test_stable_fleet_needs_no_attention():
    rng = np.random.default_rng(3)
    rows = [r for v in ("a", "b", "c") for r in _history(v, 8, rng)]
    health = fleet_health(rows)
    assert [v.vehicle for v in health] == ["a", "b", "c"]
    assert all(not v.needs_attention for v in health), [f.message for v in health for f in v.findings]
    # noise at the fits' sigma keeps the drift of every calibration within a few sigma
    assert np.nanmax([np.nanmax(tr.drift_sigma) for v in health for tr in v.trends]) < 5


def test_offset_drift_in_sigma_and_its_floor():
    rng = np.random.default_rng(4)
    rows = _history("drifty", 6, rng) + [_row("drifty", 6, [13.0, -30.0, 5.0])]    # +1 uT in x: 20 sigma
    rows += _history("tiny", 6, rng) + [_row("tiny", 6, [12.4, -30.0, 5.0])]       # 8 sigma but only 0.4 uT
    health = {v.vehicle: v for v in fleet_health(rows)}
    drift = health["drifty"].findings
    assert [f.kind for f in drift] == ["offset drift"] and drift[0].source.endswith("006.bin")
    z = health["drifty"].trends[0].drift_sigma[-1]
    # 1 uT against sigma_new (+) the history's median sigma: 1 / (0.05 * sqrt 2) = 14 sigma, less the noise
    assert z == pytest.approx(1.0 / (SIGMA_UT * np.sqrt(2)), rel=0.15)
    assert health["tiny"].findings == []
    assert fleet_health(rows)[0].vehicle == "drifty"


def test_growing_interference_and_disagreement_and_failure_rank_first():
    rng = np.random.default_rng(5)
    rows = _history("motor", 5, rng) + [_row("motor", 5, [12.0, -30.0, 5.0], interference=(0.06, 0.03, 0.15))]
    rows += _history("pair", 5, rng, instance=0) + _history("pair", 5, rng, instance=1)
    rows[-1]["compass_disagreement_deg"] = 12.0   # the newest flight's compasses are 12 deg apart
    rows += _history("quiet", 5, rng)
    rows += _history("broken", 3, rng) + [{**_row("broken", 3, [0, 0, 0]), "status": "error",
                                           "message": "bad.bin: truncated"}]
    health = fleet_health(rows)
    by = {v.vehicle: v for v in health}
    assert [f.kind for f in by["motor"].findings] == ["growing interference"]
    # severity bound by the ratio: the 3x growth is ~30 sigma
    assert by["motor"].findings[0].severity == pytest.approx(3.0 / 1.5, rel=0.05)
    assert "mGauss per A" in by["motor"].findings[0].message
    assert [f.kind for f in by["pair"].findings] == ["compasses disagree"]
    assert by["pair"].findings[0].severity == pytest.approx(12.0 / HealthThresholds().disagreement_deg)
    assert [f.kind for f in by["broken"].findings] == ["latest log error"]
    # ranked by severity; the vehicles without findings last
    assert [v.vehicle for v in health] == ["pair", "motor", "broken", "quiet"]


def test_interference_of_another_signal_is_not_compared():
    rng = np.random.default_rng(7)
    rows = _history("v", 5, rng)
    rows.append({**_row("v", 5, [12.0, -30.0, 5.0], interference=(3.0, 1.0, 2.0)), "interference_signal": "throttle"})
    assert fleet_health(rows)[0].findings == []


def test_field_anomaly_at_a_site():
    rng = np.random.default_rng(6)
    rows = [r for v in ("a", "b", "c", "d") for r in _history(v, 3, rng, job="calibrate", field_ut=50.0)]
    rows.append(_row("e", 0, [1, 2, 3], job="calibrate", field_ut=56.0))             # 12 % above the site's median
    rows.append(_row("f", 0, [1, 2, 3], job="calibrate", field_ut=56.0, site=(10.0, 10.0)))  # alone at its site
    found = site_anomalies(rows)
    assert [(f.vehicle, f.kind) for f in found] == [("e", "field anomaly")]
    assert found[0].severity == pytest.approx(12.0 / 5.0, rel=1e-6)
    # a flight fit fixes the field to the model: its anomaly is a held-back residual far above the site's
    flights = [r for v in "ghij" for r in _history(v, 2, rng)]
    flights.append(_row("k", 0, [1, 2, 3], residual_mg=15.0))
    assert [(f.vehicle, round(f.severity, 3)) for f in site_anomalies(flights)] == [("k", round(5 / 3, 3))]


def test_latest_keeps_the_newest_row_of_a_forced_rerun():
    old = _row("a", 0, [1, 2, 3])
    new = {**old, "offset_x": 9.0, "run_at": "2026-03-01T00:00:00.000000+00:00"}
    assert latest([new, old]) == [new]
