"""`flight --model rotation` (a model given, not chosen) counts what the default export drops of the rotation as
auto does (``workflow.count_rotation_left`` -> ``rotation_left.export_left``), whatever the firmware: before, only
"auto" counted it, and the simulated YAW_45 + 0.5 deg compass on an enum-only ArduPilot (seed 1) was predicted
0.025 deg for a default export (COMPASS_ORIENT 1, dropping the 0.5 deg) whose true level error is 0.66 deg.

* custom-angle firmware (CUST_ROT_ENABLE): the same figure as auto, stated, not judged (--rotation custom removes it);
* enum-only firmware: the nearest entry's drop, counted and judged, the exported parameters' (W' = E S) true level
  heading error within the band test_export_drop_counted derives (twice the parameters' part, plus how far the
  fitted drop differs between the flight's attitudes and level ones);
* an internal compass (COMPASS_EXTERNAL 0, which keeps only the symmetric part: W' = S), the same band; a 3 deg
  residual mount is refused at the default limit as a rotation the firmware cannot carry."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import compasscal.flight.workflow as workflow
from compasscal.flight.workflow import ROTATION_PART, FlightRefused, flight_prediction, run_flight
from compasscal.geometry.orientations import ORIENTATIONS

from test_enum_snap import _enum_only_log
from test_export_drop_counted import _custom_log, default_export_band


def _internal_log(seed: int, residual_deg: float):
    log, truth, M = _enum_only_log(seed, residual_deg, entry=ORIENTATIONS[0])
    mag = log.mags[0]
    params = {**mag.onboard["parameters"], "COMPASS_EXTERNAL": 0}
    return replace(log, mags={0: replace(mag, onboard={**mag.onboard, "parameters": params})}), truth, M


def _fly(monkeypatch, log, **options):
    monkeypatch.setattr(workflow, "read_flight", lambda path, units=None: log)
    return run_flight("simulated.bin", **options)


def _band_check(fit, truth, M, E):
    """The exported calibration W' = E S (E: the rotation the firmware applies in the log's axes) against the
    prediction, within test_export_drop_counted's band."""
    true, band = default_export_band(fit, truth, M, E)
    assert abs(fit.predicted_heading_error_deg - true) <= band


@pytest.mark.parametrize("seed", [0, 1])
def test_custom_firmware_explicit_rotation_counts_what_auto_counts(monkeypatch, seed):
    log, _, _ = _custom_log(seed)
    given = _fly(monkeypatch, log, structure="rotation").compasses[0].fit
    auto = _fly(monkeypatch, log).compasses[0].fit
    assert auto.structure == given.structure == "rotation"
    assert given.prediction_parts[ROTATION_PART] == pytest.approx(auto.prediction_parts[ROTATION_PART], rel=1e-9)
    assert given.predicted_heading_error_deg == pytest.approx(auto.predicted_heading_error_deg, rel=1e-9)
    # stated, not judged: --rotation custom writes it; a limit below the drop but above the rest accepts it
    limit = 0.5 * (given.prediction_parts[ROTATION_PART] + flight_prediction(given)["level_from_parameters"])
    assert _fly(monkeypatch, log, structure="rotation", max_heading_error_deg=limit).compasses[0].fit


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_enum_only_firmware_explicit_rotation_counts_the_entrys_drop(monkeypatch, seed):
    log, truth, M = _enum_only_log(seed, 0.5)
    fit = _fly(monkeypatch, log, structure="rotation").compasses[0].fit
    assert fit.structure == "rotation" and fit.prediction_parts[ROTATION_PART] > 0.25   # the 0.5 deg the entry drops
    _band_check(fit, truth, M, M)   # the firmware applies the entry YAW_45 = M


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_internal_compass_explicit_rotation_counts_what_the_symmetric_part_drops(monkeypatch, seed):
    log, truth, M = _internal_log(seed, 1.0)
    fit = _fly(monkeypatch, log, structure="rotation", max_heading_error_deg=20.0).compasses[0].fit
    assert fit.structure == "rotation" and fit.prediction_parts[ROTATION_PART] > 0.3
    _band_check(fit, truth, M, np.eye(3))   # the firmware keeps only S: E = I
    log3, _, _ = _internal_log(seed, 3.0)
    with pytest.raises(FlightRefused) as refused:
        _fly(monkeypatch, log3, structure="rotation")
    assert refused.value.reason["kind"] == "rotation_firmware_cannot_carry"
    assert "COMPASS_EXTERNAL = 0" in str(refused.value)
