"""What the pipeline computes once and reuses (issue 23): the rotation check's fits on its training blocks are the
fits auto's held-back choice and the identity check make on the same rows: reused, the calibration the same."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from compasscal.estimators import full_accel
from compasscal.pipeline import run as run_module
from compasscal.simulation import simulate


def _calibrate(rec, monkeypatch, reuse: bool):
    fits: list[int] = []
    real_fit = full_accel.fit
    monkeypatch.setattr(full_accel, "fit", lambda *a, **k: fits.append(len(a[0])) or real_fit(*a, **k))
    if not reuse:   # the rotation check keeps its fits to itself, as before
        real_check = run_module.rotation_supported
        monkeypatch.setattr(run_module, "rotation_supported", lambda *a: real_check(*a[:4]))
    cal = run_module.run_calibration(rec).calibration.to_dict()
    monkeypatch.undo()
    cal.pop("created", None)
    return cal, fits


def test_the_choice_reuses_the_rotation_checks_training_fits(monkeypatch):
    rec = simulate(20_000, motion="sphere", noise_std=0.3, misalignment_deg=1.5, seed=1).recording
    reused, fits = _calibrate(rec, monkeypatch, reuse=True)
    again, fits_before = _calibrate(rec, monkeypatch, reuse=False)
    assert reused["model"] == "full-accel" and reused == again
    train = int(np.count_nonzero(~run_module.identity.held_back_rows(len(rec))))
    # every row, the rotation check's training blocks once (and the choice's refit of them before)
    assert fits == [20_000, train] and fits_before == [20_000, train, train]


def test_without_a_gyro_the_identity_check_reuses_it(monkeypatch):
    # no gyro: no held-back choice, but the identity check refits the chosen model on the same training blocks
    sim = simulate(20_000, motion="sphere", noise_std=0.3, misalignment_deg=1.5, seed=2)
    rec = replace(sim.recording, gyro_rad_s=None)
    reused, fits = _calibrate(rec, monkeypatch, reuse=True)
    again, fits_before = _calibrate(rec, monkeypatch, reuse=False)
    assert reused["model"] == "full-accel" and reused == again
    assert len(fits) == 2 and len(fits_before) == 3
