"""`compasscal flight` then `compasscal export` with the defaults: flight chooses a rotation model only where the
log's firmware carries that rotation exactly, and export's default (``--rotation auto``) then writes it exactly, as
the custom angles the log's parameters show the firmware has (ArduPilot CUST_ROT_ENABLE, or the older
COMPASS_CUS_ROLL with COMPASS_ORIENTn = 100; PX4 CAL_MAGn_ROLL). Where the log shows none, the rotation model is
scored but no candidate (``workflow.not_expressible``), so the default export never refuses or drops a rotation
flight chose, and the exported parameters are what flight scored."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from compasscal.core.errors import CompassCalError
from compasscal.core.limits import MAX_HEADING_ERROR_DEG
from compasscal.export import ExportOptions, PredictedErrorRefused, RotationLossError, export_calibration
from compasscal.export.rotation import polar_decomposition
from compasscal.flight import run_flight, simulated_log
from compasscal.flight.fit import fit_flight, prepare_samples
from compasscal.flight.workflow import not_expressible, to_calibration
from compasscal.geometry.orientations import rotation_angle_deg
from compasscal.io.log import Firmware
from compasscal.simulation.flight import simulate_flight
from _support.shared_data import shared_data
from test_export_ardupilot import load_param_file
from test_export_mounting import ardupilot_field

#: a mounting rotation the flight resolves clearly (its predicted heading error is ~0.03 deg, bench_flight's table)
MOUNT_DEG = 6.0


def _ardupilot_view(log, custom: str | None):
    """The simulated flight as an ArduPilot log of external compass 0, COMPASS_ORIENT 0, whose parameters hold
    ``custom`` (a custom rotation parameter name, or None: a firmware without them)."""
    params = {"COMPASS_ORIENT": 0, "COMPASS_EXTERNAL": 1, **({custom: 0.0} if custom else {})}
    onboard = {"autopilot": "ardupilot", "applied": False, "undone": True, "parameter_slot": 0, "parameters": params}
    return replace(log, format="dataflash", mags={0: replace(log.mags[0], onboard=onboard)},
                   firmware=Firmware("ardupilot"))


def _flight(seed: int, custom: str | None):
    flight, truth = simulate_flight(seed=seed, duration_s=300.0, mount_deg=MOUNT_DEG)
    ap = _ardupilot_view(simulated_log(flight), custom)
    samples = prepare_samples(ap, 0)
    fit = fit_flight(samples, not_expressible=not_expressible(ap, 0))
    return fit, to_calibration(fit, samples, ap, 0), samples, truth


def _level_heading_error_deg(apply, truth) -> float:
    """The largest heading error at level, every 5 deg of yaw, of ``apply`` (raw -> calibrated) against the truth."""
    from scipy.spatial.transform import Rotation

    yaw = np.radians(np.arange(0.0, 360.0, 5.0))
    b = Rotation.from_euler("Z", yaw[:, None]).inv().apply(truth.field_ned_ut)
    c = apply(truth.readings(b, np.zeros(yaw.size)))
    d = np.degrees(np.arctan2(c[:, 1], c[:, 0]) - np.arctan2(b[:, 1], b[:, 0]))
    return float(np.max(np.abs((d + 180) % 360 - 180)))


@pytest.mark.parametrize("seed, custom", [(0, "CUST_ROT_ENABLE"), (1, "COMPASS_CUS_ROLL")])
def test_a_firmware_with_custom_angles_gets_the_rotation_by_default(tmp_path, seed, custom):
    fit, cal, _, truth = _flight(seed, custom)
    assert fit.structure == "rotation"
    # known truth: the fitted mounting rotation, and the level heading it gives, within 4x the fit's own predicted
    # heading error (its parameter covariance; seeds 0 and 1: 0.040 / 0.045 deg against 0.022 / 0.025 predicted)
    r_fit, _ = polar_decomposition(fit.W)
    r_true, _ = polar_decomposition(truth.W)
    assert rotation_angle_deg(r_fit @ r_true.T) <= 4.0 * fit.predicted_heading_error_deg
    notes = export_calibration(cal, "ardupilot", tmp_path / "c.param")   # the defaults
    assert any("written exactly as custom angles" in n for n in notes)
    assert any("default --rotation auto" in w for w in cal.warnings)
    p = load_param_file(tmp_path / "c.param")
    assert p["COMPASS_ORIENT"] == (101 if custom == "CUST_ROT_ENABLE" else 100)
    # what flight scored is what the firmware applies: ArduPilot's rotate_field + correct_field of the exported
    # parameters on the raw readings, against the flight calibration (mGauss; the fit's scale to the site's field)
    raw_ut = truth.readings(truth.true_field_body_ut[:500], np.zeros(500))
    firmware = ardupilot_field(raw_ut * 10.0, p)
    ours = (fit.W @ (raw_ut - fit.offset).T).T * 10.0
    k = np.linalg.norm(firmware, axis=1).mean() / np.linalg.norm(ours, axis=1).mean()
    assert np.max(np.linalg.norm(firmware - k * ours, axis=1)) <= 1e-4 * np.linalg.norm(firmware, axis=1).max()
    worst = _level_heading_error_deg(lambda m: (fit.W @ (m - fit.offset).T).T, truth)
    assert worst <= 4.0 * fit.predicted_heading_error_deg + 1e-3


def test_a_firmware_without_custom_angles_is_not_given_a_rotation(tmp_path):
    fit, cal, _, _ = _flight(0, None)
    barred = [sc for sc in fit.scores if sc.firmware]
    assert fit.structure != "rotation" and barred and all(sc.structure == "rotation" for sc in barred)
    assert "CUST_ROT_ENABLE" in barred[0].firmware and "nearest orientation" in barred[0].firmware
    assert cal.frame == "sensor"
    notes = export_calibration(cal, "ardupilot", tmp_path / "c.param")
    assert not any("rotation" in n for n in notes)
    assert "COMPASS_ORIENT" not in load_param_file(tmp_path / "c.param")   # kept as it is


@pytest.mark.parametrize("seed", [0, 1])
def test_the_rotation_a_firmware_cannot_take_is_stated_with_what_it_costs(seed):
    """The chosen model (iron) leaves the 6 deg mounting rotation: its parameters' predicted error (0.4-0.5 deg) does
    not see it, so the flight measures what the better-fitting rotation model turns the heading by (counted in the
    predicted error: tests/flight/test_workflow_rotation_left.py) and states it, against the truth: the written
    calibration's heading error over the flight's true attitudes (95th percentile), within the rounding to 0.1 deg
    plus the rotation model's own error (seeds 0-2: 4.2 / 8.3 / 10.5 stated, 4.16 / 8.25 / 10.57 true)."""
    import re

    from compasscal.flight.workflow import rotation_left, with_rotation_left

    fit, _, samples, truth = _flight(seed, None)
    left = rotation_left(fit, samples, lambda sc: fit_flight(samples, structure=sc.structure,
                                                             with_signal=sc.with_signal))
    assert left["why"].startswith("the log's parameters hold neither CUST_ROT_ENABLE")
    note = with_rotation_left(fit, left).notes[-1]
    assert "mounting rotation the firmware cannot carry (the log's parameters hold neither CUST_ROT_ENABLE" in note
    stated = float(re.search(r"up to ([0-9.]+) deg, 95th percentile", note).group(1))
    ned = truth.true_attitude.apply(fit.apply(samples.raw, samples.signal))
    d = np.degrees(np.arctan2(ned[:, 1], ned[:, 0]) - np.arctan2(truth.field_ned_ut[1], truth.field_ned_ut[0]))
    true = float(np.percentile(np.abs((d + 180) % 360 - 180), 95))
    assert true > 2.0 and abs(stated - true) <= 0.05 + 0.2   # rounding + 4x the rotation model's 0.02-0.05 deg
    # a firmware with custom angles takes the rotation model: nothing is left to state
    fit_c, _, samples_c, _ = _flight(seed, "CUST_ROT_ENABLE")
    assert rotation_left(fit_c, samples_c, lambda sc: pytest.fail("no refit")) == {}


def test_explicit_custom_on_a_firmware_without_it_warns(tmp_path):
    fit, cal, samples, _ = _flight(0, "CUST_ROT_ENABLE")
    prov = cal.metadata["provenance"]
    bare = {k: v for k, v in prov["onboard_parameters"].items() if k != "CUST_ROT_ENABLE"}
    cal = replace(cal, metadata={**cal.metadata, "provenance": {**prov, "onboard_parameters": bare}})
    with pytest.raises(RotationLossError):   # the default then writes the nearest entry: 6 deg dropped, refused
        export_calibration(cal, "ardupilot", tmp_path / "a.param")
    notes = export_calibration(cal, "ardupilot", tmp_path / "c.param", options=ExportOptions(rotation="custom"))
    assert any("--rotation custom: the log's parameters hold neither CUST_ROT_ENABLE" in n for n in notes)


#: what each shared log lacks for the field model, as bench_flight gives it (MISSING_INPUTS there)
_INPUTS = {"px4_sample.ulg": {"date": "2017-01-01", "position": (40.43, -86.93, 0.0)}}
LOGS = ["ardupilot_plane_test.BIN", "arduplane_sitl_vtol.tlog", "px4_esc_status_log.ulg", "px4_sitl_tagged_params.ulg",
        "arduplane_423_center_0003.bin", "dronekit_la_log171.bin", "px4_sample.ulg"]


@pytest.mark.parametrize("name", LOGS)
def test_flight_then_the_default_export_never_refuses_a_rotation(tmp_path, name):
    """Every shared log (tuning and judging), every compass flight calibrates: the default export writes it without
    refusing or dropping a rotation, so the file carries the model flight scored. The limit is raised so that the
    compasses flight refuses on their predicted error are exported too (dronekit_la_log171.bin compass 0: its 5.1 deg
    mounting rotation the firmware cannot carry): it decides acceptance, not the model."""
    path = shared_data(f"logs/{name}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            result = run_flight(path, instances="all", max_heading_error_deg=50.0, **_INPUTS.get(name, {}))
        except CompassCalError as err:   # ardupilot_plane_test.BIN: 0.8 s of MAG data, too few samples to fit
            assert "usable samples" in str(err) and "rotation" not in str(err), str(err)
            return
        fmt = str(result.log.firmware)
        for inst, r in result.compasses.items():
            try:
                notes = export_calibration(r.calibration, fmt, tmp_path / f"{inst}.param")
            except PredictedErrorRefused as err:
                # a compass flight accepted only at the raised limit: export judges the calibration's own error too
                # (at the default limit it refuses it for that, naming it, not for a rotation)
                assert r.fit.predicted_heading_error_deg > MAX_HEADING_ERROR_DEG, str(err)
                assert "calibration's own predicted heading error" in str(err)
                continue
            except RotationLossError as err:
                pytest.fail(f"{name} compass {inst}: flight chose {r.fit.structure}, the default export refused "
                            f"its rotation: {err}")
            except CompassCalError as err:
                # readings calibrated onboard (residual mode): composed with the log's CAL_MAGn_* where the log and
                # its firmware take the model (export.px4_compose), else refused naming what is missing (flight
                # cannot see those rules: it sits below export; bench_flight scores the best model export writes)
                assert r.calibration.metadata["provenance"]["onboard_calibration_applied"], str(err)
                assert "cannot be composed with the log's onboard calibration" in str(err), str(err)
                continue
            assert not any("leaves" in n and "unexpressed" in n or "cannot carry" in n for n in notes), notes
