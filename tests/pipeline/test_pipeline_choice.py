"""auto's model choice on the held-back kinematic criterion (issue 20), against simulated truth: the model that
represents the sensor's soft iron (diagonal: axis; coupled: full) is chosen, the criterion sees it in heading terms;
without a gyro, BIC decides as before."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from compasscal.pipeline import run_calibration
from compasscal.simulation import simulate

SCALES = np.diag([1.08, 0.95, 1.02])


#: symmetric soft iron coupling the axes: only the full model represents it
COUPLED = np.array([[1.0, 0.03, 0.0], [0.03, 1.0, 0.02], [0.0, 0.02, 1.0]])


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("distortion, right", [(SCALES, ("axis", "full")), (COUPLED, ("full",))])
def test_the_model_that_represents_the_soft_iron_is_chosen(seed, distortion, right):
    sim = simulate(4000, motion="sphere", duration_s=60.0, distortion=distortion, seed=seed)
    rec = replace(sim.recording, accel_mps2=None)   # magnetometer and gyro: full-accel is not a candidate
    cal = run_calibration(rec).calibration
    choice = cal.quality["model_choice"]
    assert choice["criterion"] == "held-back kinematic" and cal.model in right, choice
    costs = choice["kinematic_cost"]
    # the lowest held-back cost of the usable models; a 5-8 % scale or coupling error turns the field's directions
    # by 1-3 deg, so a sphere (where usable at all) follows the gyro worse
    assert costs[str(cal.model)] == min(costs.values()) and len(costs) >= 2
    assert "sphere" not in costs or costs[str(cal.model)] < costs["sphere"]


def test_without_a_gyro_bic_decides():
    sim = simulate(2000, motion="sphere", distortion=SCALES, seed=2, with_gyro=False)
    cal = run_calibration(replace(sim.recording, accel_mps2=None)).calibration
    assert cal.quality["model_choice"]["criterion"] == "BIC"
