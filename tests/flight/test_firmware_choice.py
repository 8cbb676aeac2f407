"""`flight` chooses only what the vehicle's firmware takes: a model whose parameters the log's firmware cannot express
(a rotation its orientation parameter cannot carry: ``core.firmware.rotation_fate``, the rule export applies) is
scored but not a candidate, so that `flight` then `export` with the defaults never meets a model the firmware cannot
take. A rotation the firmware carries exactly (custom angles, which the log's parameters show it has) stays a
candidate, and the default export (--rotation auto) writes it so (the flight's note says so); one it carries only
as the nearest enum entry is no candidate as fitted (tests/export/test_export_flight_rotation.py), only snapped to
that entry (tests/flight/test_enum_snap.py)."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from compasscal.core.firmware import rotation_fate
from compasscal.export.options import ExportOptions
from compasscal.export.rotation import RotationLossError
from compasscal.export.writer import export_text
from compasscal.flight.fit import fit_flight, prepare_samples
from compasscal.flight.workflow import not_expressible, to_calibration
from compasscal.io.log import Firmware
from flight_helpers import simulate_flight


def ardupilot_view(log, orient: int, extern: int = 1, custom: str | None = None):
    """The simulated log as an ArduPilot DataFlash log of compass 0 with COMPASS_ORIENT ``orient`` (``custom``: the
    custom rotation parameter its firmware has, e.g. CUST_ROT_ENABLE; None: none)."""
    onboard = {"autopilot": "ardupilot", "applied": False, "undone": True, "parameter_slot": 0,
               "parameters": {"COMPASS_ORIENT": orient, "COMPASS_EXTERNAL": extern,
                              **({custom: 0.0} if custom else {})}}
    mags = {0: replace(log.mags[0], onboard=onboard)}
    return replace(log, format="dataflash", mags=mags, firmware=Firmware("ardupilot"))


@pytest.mark.parametrize("orient, extern, fate", [(38, 1, "dropped"), (0, 0, "dropped"), (0, 1, "carried"),
                                                  (2, 1, "carried")])
def test_flight_and_export_read_the_same_rule(orient, extern, fate):
    log, _ = simulate_flight(seed=1, duration_s=120.0)
    ap = ardupilot_view(log, orient, extern, custom="CUST_ROT_ENABLE")   # a firmware with custom rotations
    barred = not_expressible(ap, 0)
    assert ("rotation" in barred) == (fate != "carried")
    if fate == "carried":   # a rotation fit of it is exported exactly by the default export, and says so
        fit = fit_flight(prepare_samples(ap, 0), structure="rotation", not_expressible=barred)
        cal = to_calibration(fit, prepare_samples(ap, 0), ap, 0)
        assert any("default --rotation auto" in w for w in cal.warnings)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            text, _ = export_text(cal, "ardupilot")
        assert "CUST_ROT1_ROLL" in text
        # without custom rotation parameters in the log the firmware carries only the nearest entry: not a candidate
        assert "CUST_ROT_ENABLE" in not_expressible(ardupilot_view(log, orient, extern), 0)["rotation"]
        return
    # the reason flight names is export's: a rotation fit of this log is refused by the default export for it
    fit = fit_flight(prepare_samples(ap, 0), structure="rotation", not_expressible=not_expressible(ap, 0, "rotation"))
    with pytest.raises(RotationLossError) as err, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        export_text(to_calibration(fit, prepare_samples(ap, 0), ap, 0), "ardupilot")
    assert barred["rotation"].split("; to lose none")[0] in str(err.value)
    assert "--model rotation: the firmware cannot take its parameters" in " ".join(fit.notes)


@pytest.mark.parametrize("parameters", [{"COMPASS_ORIENT": 38, "COMPASS_EXTERNAL": 1}, {"COMPASS_EXTERNAL": 1}])
def test_the_remedy_named_fits_the_model_asked(parameters):
    # with auto the rotation models are no candidates, so the fit is already without a rotation: the reason says
    # so instead of advising it; with --model rotation it names the model to fit instead
    log, _ = simulate_flight(seed=1, duration_s=120.0)
    ap = ardupilot_view(log, 38)
    ap = replace(ap, mags={0: replace(ap.mags[0], onboard={**ap.mags[0].onboard, "parameters": parameters})})
    auto = not_expressible(ap, 0)["rotation"]
    assert "fit without a rotation" not in auto and "the flight fits only the models without a rotation" in auto
    assert "fit without a rotation (--model iron)" in not_expressible(ap, 0, "rotation")["rotation"]


def test_a_log_of_no_autopilot_or_a_residual_bars_nothing():
    log, _ = simulate_flight(seed=1, duration_s=120.0)
    assert not_expressible(log, 0) == {}   # a CSV-like log: every model goes into the c/json export
    assert rotation_fate({"autopilot": "px4", "board_rotation": 0, "calibration_slot": 0,
                          "onboard_parameters": {"CAL_MAG0_ROT": -1}}, None, "", "").fate == "dropped"
    assert rotation_fate({"autopilot": "px4", "calibration_slot": 0,
                          "onboard_parameters": {"CAL_MAG0_ROT": 0}}, None, "", "").fate == "refused"
    assert rotation_fate({"autopilot": "ardupilot", "onboard_parameters": {"COMPASS_ORIENT": 101,
                                                                          "COMPASS_EXTERNAL": 1}},
                         1, "COMPASS_EXTERNAL", "").fate == "refused"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_choice_skips_what_the_firmware_cannot_take_and_the_export_writes_it(seed):
    # no mounting rotation in the truth: the best model the firmware takes (iron + interference) recovers the
    # offsets to the benchmark's target (0.6 uT, bench_flight's simulated table) and the default export writes it
    log, truth = simulate_flight(seed=seed, mount_deg=0.0)
    ap = ardupilot_view(log, 38)
    samples = prepare_samples(ap, 0)
    free = fit_flight(samples)
    fit = fit_flight(samples, not_expressible=not_expressible(ap, 0))
    assert fit.structure != "rotation"
    barred = [sc for sc in fit.scores if sc.firmware]
    assert {sc.structure for sc in barred} == {"rotation"} and all(sc.determined for sc in barred)
    assert np.linalg.norm(fit.offset - truth.offset_ut) <= 0.6
    if free.structure == "rotation":   # the note names what it would have chosen
        assert any("is not a candidate: the firmware cannot take its parameters: COMPASS_ORIENT 38" in n
                   for n in fit.notes)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        text, _ = export_text(to_calibration(fit, samples, ap, 0), "ardupilot")
    assert "COMPASS_OFS_X" in text
