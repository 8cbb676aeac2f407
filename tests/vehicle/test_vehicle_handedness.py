"""Referee 2's vehicle findings against simulated truth: a mirrored magnetometer in the turn (refused where the turn
has a gyro, said unchecked where not).
"""

import dataclasses

import numpy as np
import pytest

from compasscal.core.errors import InputError
from compasscal.simulation.vehicle import SIM_SITE
from compasscal.vehicle import run_vehicle, simulate_vehicle
from compasscal.vehicle.handedness import NO_GYRO_NOTE

SITE = {"lat": SIM_SITE["lat"], "lon": SIM_SITE["lon"], "alt_km": SIM_SITE["alt_km"], "date": SIM_SITE["date"]}


@pytest.fixture(scope="module")
def sim():
    return simulate_vehicle(seed=3)


def mirrored(rec):
    """mx and my swapped, as --columns my,mx,mz reads a correctly logged sensor."""
    return dataclasses.replace(rec, mag=rec.mag[:, [1, 0, 2]].copy())


# ------------------------------------------------------------------------------------------------ handedness
def test_turn_only_refuses_a_mirrored_turn_with_a_gyro(sim):
    recs = {"turn": mirrored(sim.recordings["turn"])}
    with pytest.raises(InputError, match="heading turns against the gyro's yaw rate") as err:
        run_vehicle(recs, method="turn-only", **SITE)
    message = str(err.value)
    assert "\n" not in message and "--columns" in message and "--axes" in message


def test_turn_only_accepts_the_right_turn_unchanged(sim):
    right = run_vehicle({"turn": sim.recordings["turn"]}, method="turn-only", **SITE)
    assert not any("handedness" in n or "gyro" in n for n in right.notes), right.notes
    # the check adds no change to the fit: the offset is within its stated 3 sigma of the truth
    err = np.abs(right.result.offset - np.asarray(sim.truth["total_offset"]))
    assert np.all(err <= 3 * right.result.offset_std + 1e-9), (err, right.result.offset_std)


def test_tilt_aware_and_paper_refuse_a_turn_mirrored_against_the_bench(sim):
    recs = {k: v for k, v in sim.recordings.items() if k != "reference"}
    recs["turn"] = mirrored(recs["turn"])
    for method in ("tilt-aware", "paper"):
        with pytest.raises(InputError, match=f"method {method}: step 3 \\(--turn\\): the magnetometer heading turns"):
            run_vehicle(recs, method=method, **SITE)


def test_without_a_gyro_handedness_is_said_unchecked(sim):
    turn = dataclasses.replace(sim.recordings["turn"], gyro_rad_s=None)
    result = run_vehicle({"turn": mirrored(turn)}, method="turn-only", **SITE)
    assert NO_GYRO_NOTE in result.notes
