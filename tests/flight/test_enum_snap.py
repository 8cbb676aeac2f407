"""`flight` on a firmware that takes a mounting rotation only as an entry of the orientation enum (no custom angles):
the rotation model snapped to its nearest entry is a candidate of its own, scored as the firmware applies it (its
symmetric part fitted in the entry's axes, the entry exact), where the snap drops no more than --max-heading-error
of heading (the RMS over the flight of the heading difference from the free rotation fit, the measure
``workflow.rotation_left`` counts, in the prediction as its part ROTATION_PART). A simulated flight seen as an
ArduPilot log of external compass 0 with COMPASS_ORIENT 0 and only the enum: the compass mounted at ROTATION_YAW_45
plus a small residual is chosen as that entry and exported with COMPASS_ORIENT 1; off the entry by 6 deg, the snap drops more than the limit and the flight
is refused as before; a mount near no entry but NONE changes nothing (tests/flight/test_workflow_rotation_left.py)."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import compasscal.flight.workflow as workflow
from compasscal.core.firmware import orientation_frames
from compasscal.core.limits import MAX_HEADING_ERROR_DEG
from compasscal.export.writer import export_text
from compasscal.flight import simulated_log
from compasscal.flight.orientation import EnumOnly, EnumSnap
from compasscal.flight.workflow import ROTATION_PART, FlightRefused, not_expressible, run_flight
from compasscal.geometry.orientations import ORIENTATIONS, orientation_matrix
from compasscal.io.log import Firmware
from compasscal.simulation.flight import simulate_flight

YAW_45 = next(o for o in ORIENTATIONS if o.value == 1)


def _enum_only_log(seed: int, residual_deg: float, entry=YAW_45):
    """(FlightLog, truth, M): the simulated flight (mounting rotation ``residual_deg`` about a random axis) with
    the compass turned by the entry's matrix M (readings in its axes: v_sensor = M^T v), as an ArduPilot log whose
    parameters hold no custom rotation."""
    flight, truth = simulate_flight(seed=seed, duration_s=300.0, mount_deg=residual_deg)
    log = simulated_log(flight)
    onboard = {"autopilot": "ardupilot", "applied": False, "undone": True, "parameter_slot": 0,
               "parameters": {"COMPASS_ORIENT": 0, "COMPASS_EXTERNAL": 1}}
    mag = replace(log.mags[0], field=log.mags[0].field @ entry.matrix, onboard=onboard)
    return replace(log, format="dataflash", mags={0: mag}, firmware=Firmware("ardupilot")), truth, entry.matrix


def _run(monkeypatch, log):
    monkeypatch.setattr(workflow, "read_flight", lambda path, units=None: log)
    try:
        return run_flight("simulated.bin")
    except FlightRefused as err:
        return err


def _level_rms_deg(fit, truth, M) -> float:
    """The true RMS heading error of ``fit`` over 36 level headings (what its prediction predicts)."""
    yaw = np.radians(np.arange(0.0, 360.0, 10.0))
    b = Rotation.from_euler("Z", yaw[:, None]).inv().apply(truth.field_ned_ut)
    c = fit.apply(truth.readings(b, np.zeros(yaw.size)) @ M)
    d = (np.degrees(np.arctan2(c[:, 1], c[:, 0]) - np.arctan2(b[:, 1], b[:, 0])) + 180) % 360 - 180
    return float(np.sqrt(np.mean(d ** 2)))


@pytest.mark.parametrize("seed", range(8))
def test_an_enum_mount_with_a_small_residual_is_chosen_as_the_entry_and_exported(monkeypatch, tmp_path, seed):
    """YAW_45 + 0.5 deg: main refused this (the rotation no candidate, the iron model 45 deg off); now the snapped
    rotation is chosen, its file holds the entry exactly and the default export writes COMPASS_ORIENT 1. The
    prediction against the truth, within twice its parameters' part as for a rotation left in
    (test_workflow_rotation_left). What the snap drops is counted whether or not the free rotation beats the snapped
    model by the choice's margin (seeds 0-7, predicted / true deg: 0.21/0.16 0.42/0.44 0.48/0.51 0.31/0.34
    0.27/0.48 0.28/0.21 0.30/0.15 0.52/0.55; before, 6 of the 8 drops went uncounted, seed 4 0.107 / 0.481, and
    seeds 3-7 failed this; at 1.0 deg off the entry, seeds 0-9 are within the band too)."""
    log, truth, M = _enum_only_log(seed, 0.5)
    result = _run(monkeypatch, log)
    assert not isinstance(result, FlightRefused), str(result)
    r = result.compasses[0]
    fit = r.fit
    assert fit.orientation["enum"] == YAW_45.label and fit.structure == "iron"
    chosen = next(sc for sc in fit.scores if sc.enum and (sc.structure, sc.with_signal) == ("iron", fit.with_signal))
    assert 0 < chosen.snap_drop_deg <= MAX_HEADING_ERROR_DEG
    assert fit.prediction_parts[ROTATION_PART] == pytest.approx(chosen.snap_drop_deg)   # counted, always
    iron = next(sc for sc in fit.scores if (sc.structure, sc.with_signal, sc.enum) == ("iron", fit.with_signal, ""))
    assert chosen.heldout_plain < 0.2 * iron.heldout_plain   # the iron model as logged is 45 deg off
    U, _, Vt = np.linalg.svd(fit.W)
    np.testing.assert_allclose(U @ Vt, M, atol=1e-9)   # the file holds the entry exactly: export drops nothing
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        text, _ = export_text(r.calibration, "ardupilot")
    assert "COMPASS_ORIENT,1" in text.splitlines()
    assert any(f"chosen: rotation as {YAW_45.label}" in n for n in fit.notes)
    true = _level_rms_deg(fit, truth, M)
    params = np.sqrt(fit.predicted_heading_error_deg ** 2 - fit.prediction_parts.get(ROTATION_PART, 0.0) ** 2)
    assert abs(fit.predicted_heading_error_deg - true) <= 2 * params
    assert true < 0.6   # the 0.5 deg residual, not the 45 deg entry
    if seed == 1:   # the report names the entry, not a right-angle orientation check
        from compasscal.report.flight_report import write_flight_report
        page = write_flight_report(result, tmp_path).read_text()
        assert f"nearest orientation entry {YAW_45.label}" in page and "right-angle rotation ZYX" not in page


def test_off_the_entry_by_6_deg_the_snap_drops_too_much_and_the_flight_is_refused(monkeypatch):
    log, _, _ = _enum_only_log(1, 6.0)
    refused = _run(monkeypatch, log)
    assert isinstance(refused, FlightRefused)
    snapped = [sc for sc in refused.fit.scores if sc.enum == YAW_45.label and sc.determined]
    assert snapped and all(f"more than the {MAX_HEADING_ERROR_DEG:g} deg limit" in sc.firmware for sc in snapped)
    assert max(sc.snap_drop_deg for sc in snapped if np.isfinite(sc.snap_drop_deg)) > MAX_HEADING_ERROR_DEG
    assert not refused.fit.orientation.get("enum")
    assert f"rotation as {YAW_45.label}" in str(refused)


def test_a_mount_nearest_no_rotation_adds_no_candidate(monkeypatch):
    # the entry nearest a 6 deg mount is NONE, the axes the iron model is fitted in already: nothing new is scored
    log, _, _ = _enum_only_log(1, 6.0, entry=ORIENTATIONS[0])
    barred = not_expressible(log, 0)
    assert isinstance(barred["rotation"], EnumOnly) and "CUST_ROT_ENABLE" in barred["rotation"]
    refused = _run(monkeypatch, log)
    assert isinstance(refused, FlightRefused) and refused.reason["kind"] == "rotation_firmware_cannot_carry"
    assert not any(sc.enum for sc in refused.fit.scores)


def test_the_frames_are_exports_composition():
    m41 = orientation_matrix(0, 7, 0)   # ArduPilot's own PITCH_7 (41), newer firmware, never chosen as nearest
    left, right = orientation_frames("ardupilot", 41)
    np.testing.assert_allclose(left, np.eye(3))
    np.testing.assert_allclose(right, m41, atol=1e-15)
    left, right = orientation_frames("px4", 2)
    np.testing.assert_allclose(left, orientation_matrix(0, 0, 90), atol=1e-15)
    np.testing.assert_allclose(right, np.eye(3))
    # a compass logged at COMPASS_ORIENT 41 but mounted square fits the rotation back to square: the entry NONE
    # carries it exactly (the composition is the identity)
    entry, E = EnumSnap(*orientation_frames("ardupilot", 41), 2.5).snap(m41.T)
    assert entry.value == 0
    np.testing.assert_allclose(E, m41.T, atol=1e-12)
    with pytest.raises(ValueError):
        orientation_frames("ardupilot", None)
