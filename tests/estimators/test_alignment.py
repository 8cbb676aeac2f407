"""Whether the attitudes observe the magnetometer-to-accelerometer rotation, and its held-back validation."""

from __future__ import annotations

from compasscal.estimators import alignment
from compasscal.simulation import simulate


def test_observability():
    turn = simulate(1000, motion="turn", seed=0)
    sph = simulate(1000, motion="sphere", seed=0)
    tilt = simulate(1000, motion="tilt", max_tilt_deg=20, seed=0)
    assert not alignment.observability(turn.recording.accel_mps2)["rotation_observable"]
    assert alignment.observability(sph.recording.accel_mps2)["rotation_observable"]
    o = alignment.observability(tilt.recording.accel_mps2, tilt.field_body)
    assert o["rotation_observable"] and 10 < o["roll_std_deg"] < 20 and len(o["rotation_information"]) == 3


def test_holdout_prefers_the_rotation_when_it_is_real():
    sim = simulate(3000, motion="sphere", noise_std=0.3, misalignment_deg=1.5, seed=9)
    h = alignment.holdout_dip_std(sim.recording.mag, sim.recording.accel_mps2)
    assert h["improves"] and h["n_test"] == 900 and h["rotation_deg"] > 1.0
    # without any misalignment or non-orthogonality there is nothing to gain
    sim = simulate(3000, motion="sphere", noise_std=0.3, nonorthogonality_deg=0.0, seed=9)
    h = alignment.holdout_dip_std(sim.recording.mag, sim.recording.accel_mps2)
    assert abs(h["dip_std_with_rotation_deg"] - h["dip_std_without_rotation_deg"]) < 0.05
    assert h["rotation_deg"] < 0.5
