"""Referee L5: a flight log refused by calibrate is pointed at `compasscal flight`, not at the ground vehicle's
turn-only procedure (which a recording without an autopilot still gets)."""

from __future__ import annotations

import dataclasses

from compasscal.pipeline.refusal import turn_only_hint
from compasscal.simulation import simulate


def test_a_flight_log_is_pointed_at_compasscal_flight():
    rec = dataclasses.replace(simulate(200, seed=1).recording, source="flight.ulg", metadata={"autopilot": "px4"})
    hint = turn_only_hint(rec)
    assert "compasscal flight flight.ulg" in hint and "turn-only" not in hint


def test_a_recording_without_an_autopilot_keeps_the_turn_only_hint():
    rec = dataclasses.replace(simulate(200, seed=1).recording, source="car.csv")
    hint = turn_only_hint(rec)
    assert "compasscal vehicle --method turn-only --turn car.csv" in hint and "compasscal flight" not in hint
