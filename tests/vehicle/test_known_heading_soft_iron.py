"""known-heading against a vehicle's soft iron (referee refd: 5 % of horizontal soft iron accepted at 0.50 deg
predicted, 5.6 deg worst; 30 % at 24 deg RMS, still accepted). One pose cannot correct it; the turn shows it, so
it is measured there and counted in the prediction, and the warning names the methods that fit it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compasscal.simulation.vehicle import SIM_SITE, heading_errors_deg
from compasscal.vehicle import methods, simulate_vehicle, steps
from compasscal.vehicle.prediction import vehicle_prediction

SITE = methods.Site(SIM_SITE["lat"], SIM_SITE["lon"], SIM_SITE["alt_km"], SIM_SITE["date"])


def _run(soft_iron: float, *, tilt_deg: float = 5.0, noise_std: float = 1.5, with_turn: bool = True, seed: int = 0):
    sim = simulate_vehicle(seed=seed, tilt_deg=tilt_deg, vehicle_soft_iron=soft_iron, noise_std=noise_std,
                           n_bench=1000, n_turn=1000)
    p = {k: steps.prepare(k, r) for k, r in sim.recordings.items()}
    r = methods.known_heading(p["vehicle_level"], SITE, sim.truth["heading_deg"], bench=steps.bench_step(p["bench"]),
                              turn=p["turn"] if with_turn else None)
    worst = float(np.max(np.abs(heading_errors_deg(r.offset, r.matrix, sim.truth))))
    return r, vehicle_prediction(r), worst


@pytest.mark.parametrize("soft_iron", [0.05, 0.3])
def test_soft_iron_is_counted_so_the_stated_error_covers_the_real_one(soft_iron):
    r, pred, worst = _run(soft_iron)
    # the issue-20 rule: the realised worst heading error within 2x the predicted 1-sigma worst over yaw
    assert worst <= 2.0 * pred["level"], (worst, pred["level"])
    # and the share is the soft iron's, measured: the sim's [[1+s, s/2], [s/2, 1-s]] has eigenvalues 1 +- 1.118 s;
    # the harmonic is first order in it (second-order error ~ e^2) besides the noise's standard error
    q = r.quality["turn_soft_iron"]
    e_true = 1.118 * soft_iron
    assert q["soft_iron_size"] == pytest.approx(e_true, abs=5 * max(q["soft_iron_std"]) + e_true ** 2)
    assert pred["level_from_soft_iron"] > 0.9 * pred["level"]
    warn = [w for w in r.warnings if "shows soft iron" in w]
    assert warn and "--method tilt-aware" in warn[0] and "--reference" in warn[0]


def test_no_soft_iron_costs_only_what_the_noise_leaves():
    r, pred, worst = _run(0.0)
    q = r.quality["turn_soft_iron"]
    assert not [w for w in r.warnings if "shows soft iron" in w]
    assert q["scatter_ratio"] < steps.SOFT_IRON_SCATTER_RATIO
    # E's error is at most twice its size over the yaw (its swing plus what the pose's offset absorbed); the size
    # here is the noise's: within 3 standard errors of 0
    bound = 2.0 * math.degrees(math.hypot(*(np.abs(q["soft_iron_xx_yy_xy"]) + np.asarray(q["soft_iron_std"]))))
    assert pred["level_from_soft_iron"] <= bound
    assert np.all(np.abs(q["soft_iron_xx_yy_xy"]) <= 3.0 * np.asarray(q["soft_iron_std"]))
    assert worst <= 2.0 * pred["level"]


def test_without_a_turn_the_soft_iron_is_not_checked_and_says_so():
    r, pred, _ = _run(0.05, with_turn=False)
    assert r.quality["turn_soft_iron"] is None and "soft_iron" not in r.terms
    assert any("no turn (step 3) to check" in w for w in r.warnings)
