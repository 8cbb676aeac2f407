"""The z-sign check (``vehicle.z_sign``) under correlated noise and model error, its rule without the hard iron's
say, what its note tells the user, and turn-only's check against its own fit (reviewer rev6).

Truth: ``benchmarks/z_sign_grid.py``'s simulated recordings (``simulate_vehicle`` with AR(1) noise, an unmodelled
rotation of the magnetometer against the accelerometer, chosen offsets); mirrored = mz negated in the turn and the
vehicle-level pose. Bounds: ``Z_SIGN_SIGMA`` and ``Z_SIGN_CHI2_RATIO``, set on that grid (their comments)."""

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from compasscal.core.errors import InputError
from compasscal.pipeline.residual_correlation import newey_west_meat
from compasscal.simulation.vehicle import SIM_SITE, heading_errors_deg, simulate_vehicle
from compasscal.vehicle import run_vehicle
from compasscal.vehicle import z_sign
from compasscal.vehicle.steps import bench_step, prepare
from compasscal.vehicle.tilt_aware import tilt_aware

from _support.shared_data import shared_data

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import z_sign_grid as grid  # noqa: E402

SITE = {"lat": SIM_SITE["lat"], "lon": SIM_SITE["lon"], "alt_km": SIM_SITE["alt_km"], "date": SIM_SITE["date"]}
VN_SITE = dict(lat=42.339, lon=-71.089, date="2024-03-01", field_model="igrf14")


def negated(rec):
    return dataclasses.replace(rec, mag=np.asarray(rec.mag, dtype=float) * np.array([1.0, 1.0, -1.0]))


def mirrored(recs):
    return {k: negated(v) if k in grid.MOUNTED else v for k, v in recs.items()}


@pytest.mark.parametrize("offsets", ["o_z ~ -Bz", "h_z ~ -F"])
def test_a_model_error_with_a_misleading_hard_iron_does_not_refuse_right_recordings(offsets):
    """Failed before: a level car circling at 2 m/s^2 whose magnetometer turned 1 deg against the accelerometer
    gives a gap toward negated (+9.7 standard errors at chi2/dof 2.84 against 2.62: 1.08 times); the old rule let the
    hard iron decide a small gap, and with the sensor's z offset near -Bz or a vehicle z hard iron near -F the
    negated fit needs the smaller one: the right recordings were refused. The hard iron no longer decides: a note."""
    recs = grid.recordings(0, 0.0, 2.0, offsets, "white", "rot1", 2000)
    out = run_vehicle(recs, **SITE)
    said = [n for n in out.notes if "z sign is not confirmed" in n]
    assert len(said) == 1 and "a gap this small a model error gives" in said[0], out.notes


def test_the_statistics_null_grows_less_with_the_noises_correlation():
    """A level vehicle (nothing to tell) with AR(1) noise of phi 0.995: the textbook Newey-West bandwidth (7 lags)
    put the gap 7.7 standard errors from zero, over ``Z_SIGN_SIGMA``; the AR(1) plug-in bandwidth 4.05 (the grid's
    largest on a level vehicle without model error, 260 rows: benchmarks/z_sign_grid.py)."""
    recs = grid.recordings(3, 0.0, 0.0, "as simulated", "0.995 add", "none", 2000)
    seen = {}
    real_se = z_sign._mean_se

    def spy(d):
        seen.setdefault("d", d)
        return real_se(d)

    z_sign._mean_se, saved = spy, z_sign._mean_se
    try:
        found = grid.compare(recs, False, False)
    finally:
        z_sign._mean_se = saved
    assert found is not None
    d = seen["d"]
    textbook = float(np.mean(d)) / (math.sqrt(float(newey_west_meat((d - d.mean())[:, None])[0, 0])) / d.size)
    assert abs(textbook) > z_sign.Z_SIGN_SIGMA > abs(found[0]), (textbook, found[0])
    assert z_sign._decide(found[0], found[1]) == "untold"


def test_a_mirror_under_strongly_correlated_noise_is_refused_where_the_turn_tilts_enough():
    """Reviewer rev6: a vehicle z hard iron of -1 F and AR(1) noise of phi 0.99 (7 counts marginal, the bench's 1.5):
    at 3 deg of tilt the mirror's gap is 1.74 times but 4.7 standard errors (20 noise draws of this geometry spread
    the gap by 3.9 where the statistic's error says 3.7: ``--calibrate``): the recordings do not tell it at 5, and
    the note says what a mirror would cost and how to check. At 6 deg the same vehicle is refused."""
    recs = grid.recordings(0, 3.0, 0.0, "h_z ~ -F", "0.99 add", "none", 2000)
    out = run_vehicle(mirrored(recs), **SITE)
    said = [n for n in out.notes if "z sign is not confirmed" in n]
    assert len(said) == 1 and "do not tell it" in said[0], out.notes
    cost = z_sign.mirror_heading_error_deg(out.result.dip_deg or 59.5, 20.0)
    assert f"about {cost:.0f} deg of heading error at 20 deg of tilt" in said[0] and "--axes" in said[0], said
    assert "\n" not in said[0]
    steep = grid.recordings(0, 6.0, 0.0, "h_z ~ -F", "0.99 add", "none", 2000)
    with pytest.raises(InputError, match="looks negated against the bench's"):
        run_vehicle(mirrored(steep), **SITE)
    right = run_vehicle(steep, **SITE)
    assert not any("z sign" in n for n in right.notes), right.notes


def test_the_verdict_is_symmetric_and_ignores_the_offsets():
    """The rule reads z and the two chi2/dof only: the mirrored recordings' verdict is the right ones' turned round,
    whatever the offsets (which moved only the hard iron each sign needs)."""
    flipped = {"negated": "as given", "as given": "negated", "small gap": "small gap", "untold": "untold"}
    for offsets in grid.OFFSETS:
        recs = grid.recordings(1, 1.0, 0.0, offsets, "white", "none", 2000)
        right, mirror = grid.compare(recs, False, False), grid.compare(recs, True, False)
        assert right is not None and mirror is not None
        assert mirror[0] == pytest.approx(-right[0], rel=1e-6)
        assert z_sign._decide(*mirror[:2]) == flipped[z_sign._decide(*right[:2])] == "negated"


def test_the_stated_cost_is_the_mirrored_calibrations_own():
    """``mirror_heading_error_deg`` (the mirror read right at level) against tilt-aware's fit on mirrored recordings
    read back on right ones (measured 12.3 and 39.7 deg at 20 and 30 deg of tilt, stated 11.3 and 37.7: the ideal
    mirror, 8 and 5 % under, where the same fit on the right recordings errs 0.05 deg): within 10 % (the note
    says "about")."""
    sim = simulate_vehicle(seed=3)
    recs = {k: v for k, v in sim.recordings.items() if k != "reference"}
    flip = np.diag([1.0, 1.0, -1.0])
    fits = {}
    for name, given in (("right", recs), ("mirror", mirrored(recs))):
        p = {k: prepare(k, r) for k, r in given.items()}
        fits[name] = tilt_aware(bench_step(p["bench"]), p["turn"], p["vehicle_level"], p["bench_level"])
    for tilt in (20.0, 30.0):
        m, r = fits["mirror"], fits["right"]
        fitted = float(np.max(np.abs(heading_errors_deg(flip @ m.offset, m.matrix @ flip, sim.truth, tilt_deg=tilt))))
        own = float(np.max(np.abs(heading_errors_deg(r.offset, r.matrix, sim.truth, tilt_deg=tilt))))
        stated = z_sign.mirror_heading_error_deg(sim.truth["dip_deg"], tilt)
        assert own < 0.5 and stated == pytest.approx(fitted, rel=0.1), (tilt, stated, fitted, own)


def test_turn_only_holds_a_tilted_turn_to_its_own_fit():
    """Failed before (turn-only had no z check): a turn whose mz is negated against its accelerometer, 3 deg of tilt,
    is refused; the right one is accepted without a note; a level one cannot tell, and says so."""
    sim = simulate_vehicle(seed=3)
    with pytest.raises(InputError, match="method turn-only: the turn's magnetometer z axis looks negated against "
                                         "its accelerometer's") as err:
        run_vehicle({"turn": negated(sim.recordings["turn"])}, method="turn-only", **SITE)
    assert "\n" not in str(err.value) and "--accel-axes" in str(err.value)
    right = run_vehicle({"turn": sim.recordings["turn"]}, method="turn-only", **SITE)
    assert not any("z sign" in n for n in right.notes), right.notes
    level = simulate_vehicle(seed=3, tilt_deg=0.0)
    for turn in (level.recordings["turn"], negated(level.recordings["turn"])):
        out = run_vehicle({"turn": turn}, method="turn-only", **SITE)
        said = [n for n in out.notes if "z sign is not confirmed" in n]
        assert len(said) == 1 and "do not tell it" in said[0], out.notes


def test_turn_only_on_the_real_car_is_not_refused():
    """The real car (vn100, judging: nothing set on it): circling, so its gravity is the mean level frame and the
    turn cannot tell a mirror (measured: chi2/dof 0.51 as given, 0.50 negated, +0.7 standard errors): a note."""
    from compasscal.io import read_recording
    rec = read_recording(shared_data("real/vn100_car_circles_aryaman.csv"), units="gauss")
    out = run_vehicle({"turn": rec}, method="turn-only", max_heading_error_deg=10.0, **VN_SITE)
    said = [n for n in out.notes if "z sign is not confirmed" in n]
    assert len(said) == 1 and "do not tell it" in said[0], out.notes
