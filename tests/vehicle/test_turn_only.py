"""turn-only on a car that circles at a steady rate without ever standing: the accelerometer's gravity carries the
steady centripetal acceleration (a constant apparent roll that the rate correlation cannot see, the rate hardly
varies), the gyro's rotation axis does not (compasscal.vehicle.turn_only.gyro_level_frame)."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.simulation.vehicle import SIM_SITE, site_field
from compasscal.vehicle import methods, simulate_vehicle, steps, worst_heading_error_deg
from compasscal.vehicle.turn_only import GAIN_MISMATCH_WARN, GYRO_ACCEL_DISAGREE_DEG

SITE = methods.Site(SIM_SITE["lat"], SIM_SITE["lon"], SIM_SITE["alt_km"], SIM_SITE["date"])
CENTRIPETAL = 2.0     # m/s^2: atan(2 / 9.81) = 11.5 deg of apparent roll


def circling_only(seed: int):
    s = simulate_vehicle(seed=seed, distortion=np.diag([490.0, 490.0, 490.0]), centripetal_mps2=CENTRIPETAL,
                         tilt_deg=3.0)
    rec = s.recordings["turn"]
    n = len(rec)
    rows = np.zeros(n, dtype=bool)
    rows[int(0.3 * n) + 5:int(0.7 * n) - 5] = True        # the circling part only: no standing samples
    return s, steps.prepare("turn", rec.select(rows))


@pytest.mark.parametrize("seed", [0, 2])
def test_steady_circles_take_the_level_frame_from_the_gyro(seed):
    s, turn = circling_only(seed)
    r = methods.turn_only(turn, SITE)
    info = r.quality["gravity_info"]
    assert r.quality["gravity_mode"] == "mean level frame" and info["level_frame_source"] == "gyro rotation axis"
    # the accelerometer's mean gravity is tilted by the centripetal acceleration, the frame chosen is not
    assert info["accelerometer_frame_offset_deg"] > GYRO_ACCEL_DISAGREE_DEG
    err = r.offset - s.total_offset
    assert np.all(np.abs(err) < 3 * r.offset_std), (err, r.offset_std)
    # the residual heading error is the simulated ground slope and bumps (1.5 deg each) leaking the vertical field
    # (tan 59.5 deg = 1.7): a few degrees, not the ~20 deg the apparent roll costs with per-sample gravity
    forced = methods.turn_only(turn, SITE, gravity="per-sample")
    worst, worst_forced = (worst_heading_error_deg(x.offset, x.matrix, s.truth) for x in (r, forced))
    assert worst < 3 * 1.7 * 1.5 and worst_forced > 3 * worst, (worst, worst_forced)


def test_gain_on_a_rolling_car_is_checked_against_the_gain_free_fit():
    """A car's steady turn (the body's roll found, ``steady_turn``) with --gain: the gain check's gain-free quote is
    the isotropic fit's own horizontal scale (its common frame built without the gain), not an IndexError."""
    import math

    from compasscal.core.errors import FitRefused
    turn = steps.prepare("turn", simulate_vehicle(seed=3, centripetal_mps2=CENTRIPETAL).recordings["turn"])
    F_uT = methods.wmm(SITE)["total_nT"] / 1000
    free = methods.turn_only(turn, SITE)
    assert any("body roll" in x for x in free.steps)
    hs = free.quality["horizontal_scales"]
    r = methods.turn_only(turn, SITE, gain=504.5 / F_uT)   # the simulated z gain
    check = r.quality["gain_check"]
    assert check["horizontal_gain"] == pytest.approx(math.sqrt(hs[0] * hs[1]) / F_uT, rel=1e-9)
    # the simulated z gain is 3.5 % above the horizontal mean and the fit sees the horizontal scales ~3.6 % low (449
    # and 492 against 471.5 and 504 counts per |B|): the lot's slope, not the roll model
    # (test_the_rolled_fit_scales_right_on_a_flat_lot), within the warning's tolerance, accepted without one
    assert check["mismatch_rel"] < GAIN_MISMATCH_WARN and not [x for x in r.warnings if "horizontal scale" in x]
    with pytest.raises(FitRefused, match=r"--gain 20 counts/uT"):
        methods.turn_only(turn, SITE, gain=20.0)


def test_gain_check_prints_a_gauss_sensors_gain_in_significant_figures():
    from compasscal.vehicle.turn_checks import check_gain
    # a gauss sensor in a 50 uT field: 0.5 G per |B| on both axes, 0.0100 G per uT; 0.0112 is 12 % off: warned
    info = check_gain(0.0112, np.diag([2.0, 2.0]), 50.0, 40.0, "G")
    assert info["horizontal_gain"] == pytest.approx(0.01)
    assert "horizontal scale 0.0100 G/uT (ellipse axes 0.0100 and 0.0100)" in info["warning"]


@pytest.mark.parametrize("seed", [0, 3])
def test_the_rolled_fit_scales_right_on_a_flat_lot(seed):
    """The car-like turn's horizontal scales come out ~3.6 % low on seed 3 (``test_gain_on_a_rolling_car...``): its
    1.5-deg lot tilts the field against the circles' axis (the gyro's, the level frame) by 1.2 deg, so the circle is
    F cos(I') with I' = 60.7 deg, not the model's F cos(59.5 deg): tan(I) x 1.2 deg = 3.6 % (measured from the
    gravity turning with the heading, 0.22 +- 0.34 deg, within 2 sigma: not applied). On a flat lot (no slope, no
    bumps) the same steady-turn fit (the body's roll found, 799 samples) scales as the truth: within 4 standard errors
    of an axis of a fitted ellipse, 1.5 counts sqrt(2 / 799) over the 239-count radius (3.1e-4)."""
    s = simulate_vehicle(seed=seed, centripetal_mps2=CENTRIPETAL, tilt_deg=0.0)
    r = methods.turn_only(steps.prepare("turn", s.recordings["turn"]), SITE)
    assert any("body roll" in x for x in r.steps)
    hs = np.asarray(r.quality["horizontal_scales"])
    se = 1.5 * np.sqrt(2 / 799) / (471.5 * np.cos(np.radians(site_field()[0])))
    assert hs / np.array([471.5, 504.0]) == pytest.approx([1.0, 1.0], abs=4 * se)
