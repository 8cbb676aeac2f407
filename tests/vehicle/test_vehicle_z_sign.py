"""Referee refb's H2 (stop 38): the bench read right and the mounted recordings (turn, vehicle-level pose) with the
magnetometer's z column negated, with a site, was accepted at 0.085 deg predicted (its vehicle z hard iron absorbing
-2 Bz, chi2/dof 20 unjudged) with 26-82 deg of heading error at 20-90 deg of tilt. ``vehicle.z_sign`` fits both
hypotheses with the bench's calibration and compares their misfits (Newey-West), refusing the negated one, stating
plainly where the vehicle stood too level to tell.

Truth: ``simulate_vehicle`` (seed 3: 3 deg of tilt in the poses and the turn, no vehicle soft iron), the mounted
recordings with mz negated as another logger's convention gives them. Bounds: ``Z_SIGN_SIGMA`` (5 standard errors,
set on simulation, see its comment); the right and mirrored recordings are symmetric (the statistic changes sign),
so one bound serves both."""

import dataclasses

import numpy as np
import pytest

from compasscal.core.errors import InputError
from compasscal.simulation.vehicle import SIM_SITE, heading_errors_deg
from compasscal.vehicle import run_vehicle, simulate_vehicle
from compasscal.vehicle.steps import bench_step, prepare
from compasscal.vehicle.z_sign import Z_SIGN_CHI2_RATIO, Z_SIGN_SIGMA, _compare

SITE = {"lat": SIM_SITE["lat"], "lon": SIM_SITE["lon"], "alt_km": SIM_SITE["alt_km"], "date": SIM_SITE["date"]}
MOUNTED = ("turn", "vehicle_level")


def negated_z(rec):
    mag = np.asarray(rec.mag, dtype=float).copy()
    mag[:, 2] *= -1.0
    return dataclasses.replace(rec, mag=mag)


def mounted_negated(sim) -> dict:
    recs = {k: v for k, v in sim.recordings.items() if k != "reference"}
    recs.update({k: negated_z(recs[k]) for k in MOUNTED})
    return recs


@pytest.fixture(scope="module")
def sim():
    return simulate_vehicle(seed=3)


@pytest.mark.parametrize("method", ["tilt-aware", "paper", "known-heading"])
def test_mounted_z_negated_is_refused_with_a_site(sim, method):
    """Failed before the check: tilt-aware accepted it (0.085 deg predicted) with a z offset ~ -800 counts; every
    method that uses the bench is held to it (known-heading with the pose's true heading)."""
    with pytest.raises(InputError, match=f"method {method}: the mounted recordings' magnetometer z axis looks "
                                         "negated against the bench's") as err:
        run_vehicle(mounted_negated(sim), method=method, heading_deg=sim.truth["heading_deg"], **SITE)
    message = str(err.value)
    assert "\n" not in message and "--axes" in message and "logger" in message


def test_the_refused_calibration_was_wrong_where_tilted(sim):
    """What the refusal saves: the calibration the mirrored recordings would give is right level, wrong tilted
    (tilt-aware's fit on them, the check left out)."""
    from compasscal.vehicle.tilt_aware import tilt_aware
    p = {k: prepare(k, r) for k, r in mounted_negated(sim).items()}
    r = tilt_aware(bench_step(p["bench"]), p["turn"], p["vehicle_level"], p["bench_level"])
    # the truth's frame is the raw one as logged right: the mirrored calibration read back on right readings is
    # the calibration with its z column negated (m_z -> -m_z, o_z -> -o_z)
    flip = np.diag([1.0, 1.0, -1.0])
    offset, matrix = flip @ r.offset, r.matrix @ flip
    level = np.max(np.abs(heading_errors_deg(offset, matrix, sim.truth, tilt_deg=0.0)))
    tilted = np.max(np.abs(heading_errors_deg(offset, matrix, sim.truth, tilt_deg=20.0)))
    assert level < 1.0 and tilted > 10.0, (level, tilted)


def test_the_right_recordings_are_accepted_without_a_note(sim):
    recs = {k: v for k, v in sim.recordings.items() if k != "reference"}
    right = run_vehicle(recs, **SITE)
    assert not any("z sign" in n for n in right.notes), right.notes


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_statistic_separates_and_changes_sign(seed):
    """Both hypotheses are fitted alike, so the mirrored recordings' statistic is the right ones' negated: the right
    recordings are confirmed (below -bound), the mirrored refused (above +bound), at 3 deg of tilt."""
    s = simulate_vehicle(seed=seed)
    bench = bench_step(prepare("bench", s.recordings["bench"]))
    right = _compare(bench, prepare("turn", s.recordings["turn"]), prepare("vehicle_level", s.recordings["vehicle_level"]))
    mirror = _compare(bench, prepare("turn", negated_z(s.recordings["turn"])),
                      prepare("vehicle_level", negated_z(s.recordings["vehicle_level"])))
    assert right is not None and mirror is not None
    assert right[0] < -Z_SIGN_SIGMA < Z_SIGN_SIGMA < mirror[0], (right[0], mirror[0])
    assert mirror[0] == pytest.approx(-right[0], rel=1e-6)
    # the mirror's misfit as given is what chi2 showed unjudged (~20 at 3 deg of tilt), its negated one the noise's
    assert mirror[1][1] > 5.0 and mirror[1][-1] < 1.5, mirror[1]
    # the hard iron agrees: as given the vehicle would add ~2 F sin(dip) (1.7 F) along z, negated its true ~0.1 F
    assert mirror[2][1] > 1.0 and mirror[2][-1] < 0.2, mirror[2]


def test_a_z_axis_lying_level_is_the_gyros_to_judge():
    """The magnetometer turned 90 deg about x against the accelerometer (a sensor on a side wall): its z lies level,
    so z negated mirrors the horizontal field, the heading turns the wrong way round and the gyro's check refuses it
    first; the right recordings are accepted with no z-sign note (the check stands aside, ``Z_AXIS_MIN_VERTICAL``)."""
    from compasscal.geometry.rotations import R_body_to_ned_from_euler
    from compasscal.simulation.vehicle import PAPER_SCALE_COUNTS
    R = R_body_to_ned_from_euler(np.array([0.3]), np.array([0.2]), np.array([np.pi / 2]))[0]
    s = simulate_vehicle(seed=100, centripetal_mps2=2.0, distortion=np.diag(PAPER_SCALE_COUNTS) @ R)
    with pytest.raises(InputError, match="turns against the gyro's yaw rate"):
        run_vehicle(mounted_negated(s), **SITE)
    right = run_vehicle({k: v for k, v in s.recordings.items() if k != "reference"}, **SITE)
    assert not any("z sign" in n for n in right.notes), right.notes


@pytest.mark.parametrize("hard_iron", [{1: 0.2, -1: 2.3}, {1: 2.3, -1: 0.2}])
def test_a_small_gap_is_not_a_refusal_whatever_the_hard_iron(sim, monkeypatch, hard_iron):
    """Where the misfit's gap is significant but small (chi2/dof 1.10 against 1.00, under ``Z_SIGN_CHI2_RATIO``), a
    model error can give it (the grid's: up to 1.26 times toward the wrong sign at over 5 standard errors): a note
    that the sign is not confirmed, whichever sign the vehicle hard iron prefers (it misled both ways: the offsets
    near -Bz or -F; tests/vehicle/test_z_sign_correlated.py)."""
    import compasscal.vehicle.z_sign as z_sign
    recs = {k: v for k, v in sim.recordings.items() if k != "reference"}
    monkeypatch.setattr(z_sign, "_compare", lambda *a, **k: (8.0, {1: 1.1, -1: 1.0}, hard_iron))
    out = run_vehicle(recs, **SITE)
    said = [n for n in out.notes if "not confirmed" in n]
    assert len(said) == 1 and "a gap this small a model error gives" in said[0], out.notes


def _with_vehicle(seed, sensor_z, hard_iron_z):
    """simulate_vehicle (3 deg of tilt) with the sensor's z offset and the vehicle's z hard iron given (counts)."""
    return simulate_vehicle(seed=seed, sensor_offset=(6.0, -4.0, sensor_z),
                            total_offset=(18.5, 18.0, sensor_z + hard_iron_z))


@pytest.mark.parametrize("sensor_z, hard_iron_z", [(-415.0, -41.0), (-2.5, -500.0)])
def test_a_large_gap_decides_whatever_the_offsets(sensor_z, hard_iron_z):
    """Failed before (reviewer rev3): the hard iron negated needs is ~|2 Bz + 2 o_z + h_z|, so a sensor z offset near
    -Bz (-415 counts of F 504) made it the smaller for the right recordings too (a false note; the mirror only
    noted), and a vehicle z hard iron of -500 counts (~ -1 F) made it the smaller for the mirror (accepted with a
    note blaming a model error at chi2/dof 30 against 0.94; 12 deg wrong at 20 deg of tilt). The gap decides, the
    hard iron does not: the mirror refused (naming the mounted recordings as the odd ones, the bench's dip agreeing
    with the site's), the right recordings accepted without a note."""
    s = _with_vehicle(3, sensor_z, hard_iron_z)
    recs = {k: v for k, v in s.recordings.items() if k != "reference"}
    bench = bench_step(prepare("bench", recs["bench"]))
    mirror = _compare(bench, prepare("turn", negated_z(recs["turn"])),
                      prepare("vehicle_level", negated_z(recs["vehicle_level"])))
    assert mirror is not None and mirror[1][1] > 10 * Z_SIGN_CHI2_RATIO * mirror[1][-1], mirror
    with pytest.raises(InputError, match="looks negated against the bench's") as err:
        run_vehicle(mounted_negated(s), **SITE)
    said = str(err.value)
    assert "mounted recordings (the turn, the vehicle-level pose) are the odd ones" in said, said
    right = run_vehicle(recs, **SITE)
    assert not any("z sign" in n for n in right.notes), right.notes


def test_a_level_vehicle_cannot_tell_and_says_so():
    """No tilt anywhere: the negated z fits as well (its offset absorbs it), so both signs are accepted with a note
    that the z sign is not confirmed; the heading is then right level only."""
    s = simulate_vehicle(seed=3, tilt_deg=0.0)
    recs = {k: v for k, v in s.recordings.items() if k != "reference"}
    for given in (recs, mounted_negated(s)):
        out = run_vehicle(given, **SITE)
        said = [n for n in out.notes if "z sign is not confirmed" in n]
        assert len(said) == 1 and "do not tell it" in said[0] and "--axes" in said[0], out.notes
        assert "deg of heading error at 20 deg of tilt" in said[0], said


def test_turn_only_without_a_bench_confirms_a_right_tilted_turn(sim):
    """Turn-only without a bench holds the turn to its own fit (``z_sign``): a right turn with 3 deg of tilt is
    confirmed, nothing said (the mirror: tests/vehicle/test_z_sign_correlated.py)."""
    out = run_vehicle({"turn": sim.recordings["turn"]}, method="turn-only", **SITE)
    assert not any("z sign" in n for n in out.notes), out.notes
