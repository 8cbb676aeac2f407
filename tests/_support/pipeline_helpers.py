"""Helpers for the pipeline tests."""

from __future__ import annotations

import numpy as np

from compasscal.estimators import alignment
from compasscal.geometry.heading import tilt_compensated_heading
from compasscal.geometry.rotations import R_body_to_ned_from_euler
from compasscal.simulation.sensor import field_ned


def rotation_fails_held_back_check(monkeypatch, factor: float = 1.2) -> None:
    """Make the held-back check find the fitted rotation worse (dip-angle std ``factor`` times that without it)."""
    real = alignment.holdout_dip_std

    def worse(*args, **kwargs):
        out = real(*args, **kwargs)
        out["dip_std_with_rotation_deg"] = out["dip_std_without_rotation_deg"] * factor
        out["improves"] = False
        return out

    monkeypatch.setattr(alignment, "holdout_dip_std", worse)


def simulated_calibration(folder, seed: int):
    """(recording, calibration) paths in ``folder``: a 600-sample simulated recording and calibrate's fit of it,
    made through the command line as a user would."""
    from compasscal.cli.main import main

    rec, cal = folder / "rec.csv", folder / "cal.json"
    assert main(["simulate", "-n", "600", "--seed", str(seed), "-o", str(rec)]) == 0
    assert main(["calibrate", str(rec), "-o", str(cal)]) == 0
    return rec, cal


def worst_level_heading_error_deg(cal, distortion, offset, field_strength=50.0, dip_deg=60.0) -> float:
    """Worst heading error over 360 deg of level yaw of a calibration of a sensor with this (o, D), noise-free."""
    yaw = np.radians(np.arange(360.0))
    zero = np.zeros_like(yaw)
    b = np.einsum("nji,j->ni", R_body_to_ned_from_euler(yaw, zero, zero), field_ned(field_strength, dip_deg))
    c = cal.apply(b @ np.asarray(distortion).T + offset)
    err = tilt_compensated_heading(c, zero, zero).heading_deg - tilt_compensated_heading(b, zero, zero).heading_deg
    return float(np.max(np.abs((err + 180) % 360 - 180)))
