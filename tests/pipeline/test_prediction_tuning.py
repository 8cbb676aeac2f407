"""Rules of the prediction pinned on tuning trials (benchmarks/real/manifest.toml): the lag part's gravity estimate
(pipeline.lag.GRAVITY_WINDOW_S) against the optical attitude -- the heading error a measured magnetometer lag causes,
as the lag part states it, against the same lag's heading error with the optical attitude -- and full-accel asked for
by name refused where its rotation is unobservable."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from _support.shared_data import shared_data

from compasscal import read_recording, run_calibration
from compasscal.core.errors import FitRefused
from compasscal.data.axes import remap
from compasscal.estimators.timing import kinematic_lag_s
from compasscal.geometry.heading import heading_from_rotation
from compasscal.pipeline import lag

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks" / "real"))
from realdata import body_to_ned  # noqa: E402

#: tuning trials where the window matters: fast turns (raw accelerometer: half the figure) and fast translation
#: (a 1-s window: 2.5x); both are in the manifest's tuning list
TRIALS = ("broad/broad_16_undisturbed_fast_translation_B.csv", "broad/broad_31_disturbed_stationary_magnet_D.csv")


def _read(path: Path):
    return remap(read_recording(path, units="uT"), "flu")


def _figures(relative: str) -> dict:
    path = shared_data(f"real/{relative}")
    rec = _read(path)
    ref = np.genfromtxt(path.with_suffix(".ref.csv"), delimiter=",", names=True)
    R = body_to_ned(np.column_stack([ref["qw"], ref["qx"], ref["qy"], ref["qz"]]))
    t, b = rec.t_s, rec.mag       # as logged: BROAD is calibrated by its maker
    late = kinematic_lag_s(b, rec.gyro_rad_s, t)
    on_time = np.column_stack([np.interp(t - late, t, b[:, i]) for i in range(3)])
    err = (heading_from_rotation(b, R).heading_deg - heading_from_rotation(on_time, R).heading_deg + 180) % 360 - 180
    ok = np.isfinite(err)
    truth = float(np.sqrt(np.mean(err[ok] ** 2)))     # per sample, as the lag part states it

    def cost(down) -> float:
        original = lag.down_in_body
        lag.down_in_body = down
        try:
            value = lag.heading_cost_deg(b, rec.gyro_rad_s, rec.accel_mps2, t, late)
        finally:
            lag.down_in_body = original
        assert value is not None
        return value

    carried = lag.down_in_body
    return {"truth": truth,
            "stated": cost(carried),
            "optical": cost(lambda a, g, tt, window_s=None: R[:, 2, :]),
            "raw": cost(lambda a, g, tt, window_s=None: carried(a, g, tt, 1e-9)),
            "1s": cost(lambda a, g, tt, window_s=None: carried(a, g, tt, 1.0))}


@pytest.fixture(scope="module")
def figures() -> list[dict]:
    return [_figures(trial) for trial in TRIALS]


def test_the_gravity_estimate_states_the_lag_part_the_optical_attitude_measures(figures):
    # with the optical down itself, the first-order lag part is off the measured heading error by a few % (the
    # optical attitude's own error, the model's linearisation); the stated part may be off twice that, no more
    model_error = max(abs(f["optical"] / f["truth"] - 1.0) for f in figures)
    tolerance = 2.0 * model_error
    for f in figures:
        assert f["stated"] == pytest.approx(f["truth"], rel=tolerance), f
    # the alternatives it was chosen over miss by more on one of the two trials each
    assert max(abs(f["raw"] / f["truth"] - 1.0) for f in figures) > tolerance
    assert max(abs(f["1s"] / f["truth"] - 1.0) for f in figures) > tolerance


@pytest.mark.parametrize("trial", [TRIALS[1], "broad/broad_09_undisturbed_fast_rotation_with_breaks_B.csv"])
def test_full_accel_by_name_is_refused_where_its_rotation_is_unobservable(trial):
    # the fitting part (the first 60 %, as the benchmark fits it) of broad_31 and broad_09: their quasi-static gravity
    # directions span too little for the rotation; asked for by name, full-accel applied 90 and 24 deg (the optical
    # truth of the BROAD trials shows 0.8-2.2 deg) and realised 31 and 22 deg of heading error for a predicted 2.1
    # and 3.0: its covariance takes the rotation as determined. Now it is refused, in one line naming --model full
    rec = _read(shared_data(f"real/{trial}"))
    rows = np.arange(len(rec)) < round(0.6 * len(rec))
    with pytest.raises(FitRefused) as refused:
        run_calibration(rec.select(rows), model="full-accel", max_heading_error_deg=90.0)
    message = str(refused.value)
    assert "\n" not in message and "do not observe it" in message and "--model full" in message
    # --model full calibrates the same part
    assert run_calibration(rec.select(rows), model="full", max_heading_error_deg=90.0).calibration.model == "full"
