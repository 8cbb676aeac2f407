"""A long recording (``pipeline.represent``) decides whether gravity enters on the rows its fits use: its quasi-static
accelerometer rows all outside the representative sample, a sphere or axis asked for by name (beside the richer fits
auto makes, full-accel among them only where the sample has gravity) and auto are fitted, not an InputError naming a
model the user did not ask for (a reviewer's edge case of issue 20; before byname3's merge a ZeroDivisionError)."""

import dataclasses

import numpy as np
import pytest

from compasscal import run_calibration
from compasscal.core.errors import FitRefused
from compasscal.data.preprocess import clean, quasi_static_mask
from compasscal.pipeline import represent
from compasscal.simulation.sensor import simulate

N = 20_000


def _static_outside_the_sample(monkeypatch):
    monkeypatch.setattr(represent, "REPRESENTATIVE_ABOVE", 10_000)
    monkeypatch.setattr(represent, "REPRESENTATIVE_SAMPLES", 5_000)
    r = simulate(N, motion="sphere", seed=1, soft_iron=0.01).recording
    inside = np.zeros(N, dtype=bool)
    inside[represent.representative_rows(N)] = True
    near = np.convolve(inside, np.ones(201), "same") > 0       # 100 rows either side of the sample kept moving
    start = int(np.flatnonzero(~near)[0])
    keep = np.zeros(N, dtype=bool)
    keep[start:start + 120] = True
    accel = r.accel_mps2.copy()
    accel[~keep] *= 1.5          # |a| = 1.5 g: no quasi-static sample anywhere but the 120 kept rows
    rec = dataclasses.replace(r, accel_mps2=accel, gyro_rad_s=None)
    static = quasi_static_mask(clean(rec).recording)
    assert static.sum() >= 100 and not static[inside].any()   # gravity on all rows, none in the sample
    return rec


@pytest.mark.parametrize("model", ["sphere", "axis", "auto"])
def test_gravity_is_decided_on_the_sample_the_fits_use(monkeypatch, model):
    rec = _static_outside_the_sample(monkeypatch)
    try:
        cal = run_calibration(rec, model=model).calibration
    except FitRefused as exc:      # a refusal is an answer, but not one about a model nobody asked for
        assert "full-accel" not in str(exc), str(exc)
        return
    assert cal.model == model or model == "auto"
    assert cal.model != "full-accel"


def test_full_accel_by_name_says_the_sample_has_no_gravity(monkeypatch):
    rec = _static_outside_the_sample(monkeypatch)
    with pytest.raises(FitRefused, match="representative sample"):
        run_calibration(rec, model="full-accel")
