"""`flight` on a firmware with custom compass angles (ArduPilot CUST_ROT_ENABLE): the rotation model is a candidate,
but `compasscal export`'s default --rotation auto writes the nearest orientation entry wherever what it drops costs
no more than its --max-heading-error (``export.firmware_input.resolve_rotation``). The prediction counts that drop as
its part ``ROTATION_PART`` (``rotation_left.export_left``), and the file says --rotation custom removes it. The
simulated compass mounted at ROTATION_YAW_45 + 0.5 deg (the reviewer's repro: predicted 0.025 deg, the exported
parameters 0.657 deg): the default export writes COMPASS_ORIENT 1, and the exported parameters' true level heading
error is within the noise-derived band of what is now predicted (twice the parameters' part, as in
test_enum_snap); --rotation custom writes CUST_ROT1_* and its true error is within the band of the parameters'
part alone."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.export.options import ExportOptions
from compasscal.export.writer import export_text
from compasscal.flight.workflow import ROTATION_PART, flight_prediction

from test_enum_snap import _enum_only_log, _level_rms_deg, _run


def _custom_log(seed: int):
    log, truth, M = _enum_only_log(seed, 0.5)
    mag = log.mags[0]
    params = {**mag.onboard["parameters"], "CUST_ROT_ENABLE": 0}
    return replace(log, mags={0: replace(mag, onboard={**mag.onboard, "parameters": params})}), truth, M


def _export(cal, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        text, _ = export_text(cal, "ardupilot", options=ExportOptions(**options) if options else None)
    return text.splitlines()


def default_export_band(fit, truth, M, E):
    """(the true level heading error of the calibration the default export writes, W' = E S with E the rotation the
    firmware applies in the log's axes; the band the prediction must be within of it). The band: twice the
    parameters' part, plus how far the same fitted drop differs between the flight's attitudes (banked too, the
    measure rotation_left and the snap use: the part) and the level headings the truth is over."""
    U, s, Vt = np.linalg.svd(fit.W)
    exported = replace(fit, W=E @ (Vt.T * s) @ Vt)
    yaw = np.radians(np.arange(0.0, 360.0, 10.0))
    b = Rotation.from_euler("Z", yaw[:, None]).inv().apply(truth.field_ned_ut)
    raw = truth.readings(b, np.zeros(yaw.size)) @ M
    h = [np.degrees(np.arctan2(c[:, 1], c[:, 0])) for c in (exported.apply(raw), fit.apply(raw))]
    drop_level = float(np.sqrt(np.mean(((h[0] - h[1] + 180) % 360 - 180) ** 2)))
    band = 2 * flight_prediction(fit)["level_from_parameters"] + abs(fit.prediction_parts.get(ROTATION_PART, 0.0)
                                                                      - drop_level)
    return _level_rms_deg(exported, truth, M), band


@pytest.mark.parametrize("seed", [0, 1])
def test_the_default_exports_drop_is_counted_and_custom_removes_it(monkeypatch, seed):
    log, truth, M = _custom_log(seed)
    result = _run(monkeypatch, log)
    r = result.compasses[0]
    fit = r.fit
    assert fit.structure == "rotation"   # a firmware with custom angles takes the rotation: no snapped candidate
    part = fit.prediction_parts.get(ROTATION_PART, 0.0)
    params = flight_prediction(fit)["level_from_parameters"]
    assert part > 0.25 and part > 2 * params    # the 0.5 deg residual the entry drops, counted
    # what the default export writes: the nearest entry, with the fit's symmetric part (W' = E S)
    lines = _export(r.calibration)
    assert "COMPASS_ORIENT,1" in lines
    true_default, band = default_export_band(fit, truth, M, M)
    assert abs(fit.predicted_heading_error_deg - true_default) <= band
    # --rotation custom writes it exactly: its true error is the parameters' part alone
    assert "COMPASS_ORIENT,101" in _export(r.calibration, rotation="custom")
    true_custom = _level_rms_deg(fit, truth, M)
    assert true_custom < true_default and abs(params - true_custom) <= 2 * params
    assert any("--rotation custom" in w and f"{part:.2f} deg" in w for w in r.calibration.warnings)
    assert any("--rotation custom" in n and ROTATION_PART in n for n in fit.notes)
