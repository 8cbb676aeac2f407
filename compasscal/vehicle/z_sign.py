"""The mounted recordings' z sign against the bench's: recordings logged by different loggers (one --axes applies to
all) can give the turn and the vehicle-level pose with the magnetometer's z column negated against the bench's.
Nothing else sees it: the vehicle's z hard iron absorbs -2 Bz (836 counts against 41 true, referee refb), which puts
the level field right, the gyro's turn about the vertical is the same (``handedness``: z is not checked there), and
the dip check passes -- while every heading at 20-90 deg of tilt is 26-82 deg wrong (0.085 deg was predicted).

The recordings tell wherever the vehicle tilts: a mirror turns the tilted field's vertical part the wrong way, which
no offset follows. So the two hypotheses are fitted alike, the mounted samples with z as given and with z negated,
each with the bench's W, F and dip and its own vehicle offset (and horizontal soft iron where tilt-aware fitted one:
a 5 % soft iron that both hypotheses mismodel decided alone in simulation, 7.8 standard errors at 0.25 deg of tilt),
and their per-sample whitened misfits (field strength and the field along gravity) compared: the mean difference over
its Newey-West standard error (the residuals of a turn are autocorrelated: bumps, the slope). A rotation alone
cannot tell a mirror (the field strength is a reflection's invariant): the gravity residual is what sees it.

The misfit decides alone where its gap is large as well as significant: the hypothesis it prefers must explain
most of the other's misfit (chi2/dof at least ``Z_SIGN_CHI2_RATIO`` times smaller: a mirror at 3 deg of tilt fits at
20 against 1). Where the gap is significant but small, the vehicle's hard iron breaks the tie: the hypothesis it
prefers must also need the smaller one (z negated asks for about |2 Bz + 2 o_z + h_z|, which is the larger only
while the sensor's z offset and the vehicle's z hard iron are small against the field). A real car's turn (vn100,
circling with ~9.5 deg of apparent tilt, the turn's level frame), with turn-only's own calibration standing in for
a bench, preferred z negated by +3.4 standard errors at a small gap, where negated needed 2.34 F of hard iron
against 0.21 F as given (measured only; the car is a judging recording and no bound was set on it). At zero tilt
the two fit alike (|z| <= 2 in simulation) and the check says it cannot tell."""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import InputError
from ..geometry.attitude import tilt_deg_about
from ..heading.conventions import DIP_AGREE_DEG
from ..estimators.gravity import Prepared, accel_direction_noise, gyro_level_frame, turn_gravity
from ..pipeline.residual_correlation import newey_west_meat
from .common import MethodResult
from .steps import STEP_NAMES, Bench
from .tilt_aware import fit_horizontal_soft_iron
from .whitening import fit_offset_with_gravity, whiten, whitening

#: how many standard errors the mean misfit difference of the two hypotheses must reach to decide the z sign: a
#: heuristic bound, not a test's level (the per-sample misfits are not independent, and a model error -- the
#: vehicle's soft iron, its acceleration -- grows the statistic like sqrt(n) as the noise does not; 5 as
#: ``handedness.BIAS_SLOPE_SIGMA``). Simulated (``simulate_vehicle``; tests/vehicle/test_vehicle_z_sign.py): seeds 0-5,
#: tilt 0-20 deg, 0 and 5 % vehicle soft iron, standing or circling at 2 m/s^2, the magnetometer straight on the
#: accelerometer: at 0 deg of tilt |z| <= 2.0 either sign (a note); from 0.25 deg up the mirror +4.1 to +19 and the
#: right recordings -4.1 to -19; a 2 deg error of the bench's dip, 2 % of F or of the z scale moved no sign. With
#: tilt-aware's fit (seeds 200-203, tilt 0, 0.5, 3 deg, the same soft iron and circling): every mirror refused from
#: 0.5 deg, every right one confirmed; at 0 deg both a note.
Z_SIGN_SIGMA = 5.0
#: how many times smaller the preferred hypothesis's chi2/dof must be for the misfit to decide the z sign without the
#: hard iron's say (it explains at least half of the other's misfit). Simulated with model error (seeds 0-1, tilt 0.5
#: and 3 deg, standing or circling at 2 m/s^2, 0 and 3 % vehicle soft iron, each with a 2 % z soft iron, an offset
#: drift of 2 % of F, AR(1) noise or a bench in a 2 % stronger field; sensor z offset -2.5 and -415 counts): the
#: right sign's ratio 4.9-22 at 3 deg, 1.05-1.80 at 0.5 deg (there the hard iron decides), and no model error moved
#: the statistic to the wrong sign; a vehicle z hard iron of -1 F mirrored: 30 against 0.94.
Z_SIGN_CHI2_RATIO = 2.0
#: the magnetometer's z axis must point at least this much along the mounted vehicle's vertical (the cosine of 45
#: deg, half way) for this check to judge it: a z axis lying level (a sensor on a side wall) negated is a mirror of
#: the horizontal field, which turns the heading the wrong way round and the gyro's check (``handedness``) decides;
#: the accelerometer sees only a mirror's vertical part. Simulated, z lying level (roll 90 deg), circling at 2 m/s^2
#: (the turn's mean level frame): the right recordings' statistic reached +5.5 and +5.8 in 3 of 40 (seeds 100-119,
#: tilt 1 and 3 deg), the two hypotheses fitting alike to 3 % of chi2; at 45 deg (roll) it stayed below -2.2 (20).
Z_AXIS_MIN_VERTICAL = math.cos(math.radians(45.0))
#: why the z sign goes unconfirmed: what it costs, and what the user can do
_UNCONFIRMED = ("a magnetometer z column logged negated in them (another logger's convention) would fit as well, "
                "its vehicle z hard iron absorbing twice the vertical field, and every tilted heading would be wrong; "
                "check that every recording was logged with the same axes (one --axes applies to all)")


def check_mounted_z_sign(preps: dict[str, Prepared | None], bench: Bench | None,
                         result: MethodResult, inclination_deg: float | None = None) -> list[str]:
    """Refuse (InputError, one line) mounted recordings (the turn and the vehicle-level pose) whose magnetometer z
    column fits the bench's calibration better negated than as given, by more than ``Z_SIGN_SIGMA`` standard errors;
    a note where the recordings cannot tell (no bench dip, no turn with an accelerometer, too level a vehicle);
    nothing where the z sign is confirmed, there is no bench (nothing to check it against) or the method is turn-only
    (which does not use it). ``inclination_deg``: the site's model inclination, to say which set is the odd one."""
    turn, pose = preps.get("turn"), preps.get("vehicle_level")
    if bench is None or result.method == "turn-only" or (turn is None and pose is None):
        return []   # turn-only does not use the bench (nothing of it to say): its z is the field model's
    where = f"the mounted recordings' z sign is not confirmed against {STEP_NAMES['bench']}'s"
    if bench.dip_deg is None:
        return [f"{where}: the bench has no accelerometer (no dip to hold them to); {_UNCONFIRMED}"]
    if turn is None or not turn.has_gravity:
        return [f"{where}: no turn with an accelerometer (a still pose fits either z sign with its own offset); "
                f"{_UNCONFIRMED}"]
    vertical = _z_axis_vertical_share(bench, turn)
    if vertical < Z_AXIS_MIN_VERTICAL:
        # mostly a mirror of the horizontal field: the heading turns the wrong way round, the gyro's check (above)
        # decides it; what is left here is too small a signature, and the fits' own small asymmetries decided it
        return []
    found = _compare(bench, turn, pose, soft_iron="soft_iron_matrix" in result.quality)
    if found is None:
        return [f"{where}: too few usable samples to compare; {_UNCONFIRMED}"]
    z, chi2, hard_iron = found
    # a large gap decides alone (it does not depend on the offsets); a small one only where the hard iron agrees: the
    # hypothesis needing the smaller vehicle hard iron (z negated asks for about |2 Bz + 2 o_z + h_z|)
    large = max(chi2[1], chi2[-1]) >= Z_SIGN_CHI2_RATIO * min(chi2[1], chi2[-1])
    smaller = 1 if hard_iron[1] <= hard_iron[-1] else -1
    fits = (f"mz as given and negated fit at chi2/dof {chi2[1]:.2f} and {chi2[-1]:.2f}, {z:+.1f} standard errors apart "
            f"({Z_SIGN_SIGMA:g} decides)")
    if z > Z_SIGN_SIGMA and chi2[-1] < chi2[1] and (large or smaller == -1):
        raise InputError(
            f"method {result.method}: the mounted recordings' magnetometer z axis looks negated against the bench's: "
            f"with the bench's calibration they fit at chi2/dof {chi2[-1]:.2f} with mz negated against {chi2[1]:.2f} "
            f"as given ({z:.1f} standard errors apart, over {Z_SIGN_SIGMA:g} decides){_hard_iron_says(hard_iron)}: "
            f"every tilted heading would be wrong; {_odd_one(bench, inclination_deg)} -- check --axes / the logger's "
            "convention (one --axes applies to every recording: log them alike, or negate mz in the files that differ)")
    if z < -Z_SIGN_SIGMA and chi2[1] < chi2[-1] and (large or smaller == 1):
        return []
    if abs(z) > Z_SIGN_SIGMA:   # significant, but a small gap that the hard iron contradicts: the sign is not told
        prefers = "negated" if z > 0 else "as given"
        return [f"{where}: {fits}, but the gap is small (under {Z_SIGN_CHI2_RATIO:g} times) and {prefers} needs the "
                f"larger vehicle hard iron ({hard_iron[-1]:.2f} F negated, {hard_iron[1]:.2f} F as given): a model "
                f"error (the vehicle's soft iron, its acceleration) can give a gap this small; {_UNCONFIRMED}"]
    return [f"{where}: the recordings do not tell it ({fits}; the accelerometer tilts up to "
            f"{_tilt_deg(turn):.1f} deg, the vehicle itself less where it accelerates); {_UNCONFIRMED}"]


def _hard_iron_says(hard_iron: dict[int, float]) -> str:
    """The refusal's word on the vehicle hard iron each sign needs: agreeing, or outvoted by a large misfit gap."""
    said = f"{hard_iron[-1]:.2f} F negated, {hard_iron[1]:.2f} F as given"
    if hard_iron[-1] <= hard_iron[1]:
        return f", and negated needs the smaller vehicle hard iron ({said})"
    return (f", a gap over {Z_SIGN_CHI2_RATIO:g} times that the vehicle hard iron ({said}: the larger negated, as a "
            "sensor z offset near the vertical field or a large vehicle z hard iron gives) does not outvote")


def _odd_one(bench: Bench, inclination_deg: float | None) -> str:
    """Which set is the odd one, where the site's model inclination tells: the bench's measured dip agreeing with it
    (the bench read right, the mounted recordings not). A bench whose dip is the site's negated was refused before
    (``heading.conventions``: its dip has the wrong sign), so that case does not reach here."""
    if inclination_deg is not None and bench.dip_deg is not None and \
            abs(bench.dip_deg - inclination_deg) <= DIP_AGREE_DEG:
        return (f"the bench's dip {bench.dip_deg:+.1f} deg agrees with the site's {inclination_deg:+.1f} deg, so the "
                "mounted recordings (the turn, the vehicle-level pose) are the odd ones")
    why = "no site" if inclination_deg is None else "the bench's dip does not agree with the site's"
    return f"the recordings were logged with different z conventions ({why}: which set is the odd one is not told)"


def _compare(bench: Bench, turn: Prepared, pose: Prepared | None, *, soft_iron: bool = False
             ) -> tuple[float, dict[int, float], dict[int, float]] | None:
    """(the z-score of the mean per-sample misfit of z as given less that of z negated: > 0 where negated fits
    better, the chi2/dof of each hypothesis, the vehicle's hard iron |W (o - o_bench)| / F each needs), or None where
    too few samples are finite. The turn's gravity is tilt-aware's (per sample where reliable, else its level frame),
    the pose's per sample; ``soft_iron``: each hypothesis with its horizontal soft iron, as tilt-aware fitted one."""
    grav = gyro_level_frame(turn, turn_gravity(turn))
    sigma_g = grav.sigma_rad if grav.mode == "mean level frame" else accel_direction_noise(turn)
    parts = [(turn.mag, grav.down)] + ([] if pose is None else [(pose.mag, pose.down_rows)])
    mag = np.vstack([np.asarray(m, dtype=float) for m, _ in parts])
    down = np.vstack([d for _, d in parts])
    ok = np.isfinite(mag).all(axis=1)
    if np.count_nonzero(ok) < 20:
        return None
    mag, down = mag[ok], down[ok]
    W, F, dip, sigma_raw = bench.matrix, bench.field_strength, float(bench.dip_deg or 0.0), bench.noise_std_raw
    misfit: dict[int, np.ndarray] = {}
    chi2: dict[int, float] = {}
    hard_iron: dict[int, float] = {}
    for sign in (1, -1):
        m = mag * np.array([1.0, 1.0, float(sign)])
        o, _, chi2[sign], _ = fit_offset_with_gravity(m, down, W, F, dip, sigma_raw, sigma_g)
        S = np.eye(3)
        if soft_iron:
            o, S, _, chi2[sign] = fit_horizontal_soft_iron(m, down, W, F, dip, sigma_raw, sigma_g, o)
        misfit[sign] = _misfit(m, down, o, S @ W, F, dip, sigma_raw, sigma_g)
        # in the bench's convention (its offset is the sensor's own): what the vehicle adds
        hard_iron[sign] = float(np.linalg.norm(W @ (o - bench.offset)) / F)
    d = misfit[1] - misfit[-1]
    if not np.isfinite(d).all():
        return None
    mean = float(np.mean(d))
    se = math.sqrt(max(float(newey_west_meat((d - mean)[:, None])[0, 0]), 0.0)) / d.size
    if not se > 0:
        return None
    return mean / se, chi2, hard_iron


def _z_axis_vertical_share(bench: Bench, turn: Prepared) -> float:
    """|cos| of the angle between the magnetometer's raw z axis in the bench's calibrated frame (W's z column: the
    direction a raw z reading adds to the field) and the turn's mean down (its accelerometer's)."""
    axis = bench.matrix[:, 2] / np.linalg.norm(bench.matrix[:, 2])
    down = turn.down_rows[turn.gravity_rows()].mean(axis=0)
    return float(abs(axis @ down) / np.linalg.norm(down))


def _tilt_deg(turn: Prepared) -> float:
    """The turn's largest tilt (95th percentile, deg) of its quasi-static gravity about their mean."""
    d = turn.down_rows[turn.gravity_rows()]
    return float(np.percentile(tilt_deg_about(d, d.mean(axis=0)), 95))


def _misfit(mag: np.ndarray, down: np.ndarray, o: np.ndarray, W: np.ndarray, F: float, dip_deg: float,
            sigma_raw: float, sigma_g: float) -> np.ndarray:
    """Each sample's whitened squared misfit (field strength, and the field along gravity where it is known)."""
    c = (mag - o) @ W.T
    wts = whitening(c, down, W, sigma_raw, sigma_g)
    has = wts[3]
    g = np.where(has[:, None], down, 0.0)
    e1, e2 = whiten(np.linalg.norm(c, axis=1) - F, np.sum(c * g, 1) - F * math.sin(math.radians(dip_deg)), *wts)
    return e1 ** 2 + np.where(has, e2 ** 2, 0.0)


__all__ = ["Z_SIGN_CHI2_RATIO", "Z_SIGN_SIGMA", "check_mounted_z_sign"]
