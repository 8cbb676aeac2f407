"""A calibration's own verdict (a flight that barely turned: offsets not checked by rotation) reaches the fleet's
dataset, health and page as any other verdict does."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.fleet import FleetOptions, fleet_health
from compasscal.fleet.health import VERDICT_KIND
from compasscal.fleet.tasks import calibrate_log, calibration_columns
from compasscal.flight.still import STILL_VERDICT
from compasscal.io import read_recording
from compasscal.pipeline import run_calibration
from compasscal.report.fleet_report import write_fleet_report
from _support.shared_data import shared_data


def _row(k: int, verdict: str | None, vehicle: str = "hover") -> dict:
    row = {"source": f"/logs/{vehicle}/{k:03d}.ulg", "sha256": f"{vehicle}-{k}", "vehicle": vehicle, "instance": 0,
           "job": "flight", "status": "ok", "message": "", "log_time": f"2026-01-{k + 1:02d}T10:00:00Z",
           "run_at": "2026-02-01T00:00:00+00:00", "units": "uT", "field_strength": 50.0, "residual_mgauss": 3.0,
           "interference_signal": None, "verdict": verdict}
    for a, o in zip("xyz", (12.0, -30.0, 5.0)):
        row.update({f"offset_{a}": o, f"offset_std_{a}": 0.05})
    return row


def test_newest_still_calibration_is_a_finding_an_older_one_is_not(tmp_path):
    rows = [_row(0, None), _row(1, None), _row(2, STILL_VERDICT)]                     # the newest is still
    rows += [_row(0, STILL_VERDICT, "turned"), _row(1, None, "turned")]             # turned since
    health = {v.vehicle: v for v in fleet_health(rows)}
    found = health["hover"].findings
    assert [f.kind for f in found] == [VERDICT_KIND] and found[0].severity == 1.0
    assert STILL_VERDICT in found[0].message and found[0].source.endswith("002.ulg")
    assert health["hover"].needs_attention and health["turned"].findings == []
    page = write_fleet_report(list(health.values()), tmp_path / "page", rows=len(rows)).read_text()
    assert page.count(STILL_VERDICT) == 2          # the attention table and the vehicle's newest calibration
    assert "<th>newest calibration</th>" in page and "<td>accepted</td>" in page


def test_columns_carry_the_calibrations_verdict():
    plain = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="sphere")
    assert calibration_columns(plain)["verdict"] is None


def test_heading_error_column_is_what_calibrate_judges():
    """The worst of level and 30 deg tilt, less the lag part (as --max-heading-error judges it), not level alone:
    on the tuning recording CK-Explorer the 30 deg tilt figure is the larger."""
    cal = run_calibration(read_recording(shared_data("real/ckexplorer_acc_mag_log.csv"))).calibration
    pred = cal.quality.prediction
    assert pred.tilt30 > pred.level and not pred.from_lag   # no gyro: no lag part
    assert calibration_columns(cal)["predicted_heading_error_deg"] == pred.tilt30
    # with a lag part: it is taken out in quadrature, as the refusal does
    lagged = replace(cal, quality=cal.quality.replace(predicted_heading_error_deg=replace(pred, from_lag=0.5)))
    judged = calibration_columns(lagged)["predicted_heading_error_deg"]
    assert judged == pytest.approx(math.sqrt(pred.tilt30 ** 2 - 0.25), rel=1e-12) and judged < pred.tilt30


def test_still_flight_row_from_a_tuning_log():
    """px4_sitl_tagged_params (tuning set) barely turns: its row says what its offsets are."""
    log = str(shared_data("logs/px4_sitl_tagged_params.ulg"))
    rows = calibrate_log(log, "sha", FleetOptions(job="flight", instance="0"))
    assert [r["status"] for r in rows] == ["ok"] and rows[0]["verdict"] == STILL_VERDICT
