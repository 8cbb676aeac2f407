"""The mounted recordings' z sign against the bench's: recordings logged by different loggers (one --axes applies to
all) can give the turn and the vehicle-level pose with the magnetometer's z column negated against the bench's.
Nothing else sees it: the vehicle's z hard iron absorbs -2 Bz (836 counts against 41 true, referee refb), which puts
the level field right, the gyro's turn about the vertical is the same (``handedness``: z is not checked there), and
the dip check passes -- while the tilted headings are wrong (``mirror_heading_error_deg``: 11 deg at 20 deg of tilt,
38 at 30 at the simulated site; tilt-aware's fit on mirrored recordings 12.3 and 39.7, tests/vehicle/
test_z_sign_correlated.py; 0.085 deg was predicted).

The recordings tell wherever the vehicle tilts: a mirror turns the tilted field's vertical part the wrong way, which
no offset follows. So the two hypotheses are fitted alike, the mounted samples with z as given and with z negated,
each with the bench's W, F and dip and its own vehicle offset (and horizontal soft iron where tilt-aware fitted one),
and their per-sample whitened misfits (field strength and the field along gravity) compared: the mean difference over
its standard error under the misfits' correlation in time (``_mean_se``: bumps, the slope, correlated noise). A
rotation alone cannot tell a mirror (the field strength is a reflection's invariant): the gravity residual sees it.

The rule (``_decide``) reads only that statistic and the two chi2/dof: significant (``Z_SIGN_SIGMA``) and large (the
preferred hypothesis's chi2/dof ``Z_SIGN_CHI2_RATIO`` times smaller); the mirrored recordings' statistic is the right
ones' negated, so one rule serves both. The vehicle hard iron each sign needs no longer breaks ties: where the
sensor's z offset is near -Bz or the vehicle's z hard iron near -F it prefers the wrong sign, and with a model error
that gave a small significant gap it refused right recordings (a 1 deg rotation of the magnetometer against the
accelerometer, circling; test_z_sign_correlated.py). Turn-only, without a bench, holds the turn to its own fit and
the site's inclination the same way. The real car (vn100, judging: nothing set on it) circles, so its gravity is the
turn's mean level frame, which cannot tell a mirror: turn-only's check gives chi2/dof 0.51 as given, 0.50 negated,
+0.7 standard errors, a note (test_z_sign_correlated.py, the one source of these figures). The accelerometer's
gravity sign cannot tell it (a z column negated in the magnetometer alone leaves the accelerometer right), nor the
raw z's mean against the field model (the z offset is unknown without a bench: the hard iron's argument)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..geometry.attitude import tilt_deg_about, wrap180
from ..geometry.heading import tilt_compensated_heading
from ..geometry.rotations import R_body_to_ned_from_euler
from ..heading.conventions import DIP_AGREE_DEG
from ..estimators.gravity import Prepared, accel_direction_noise, gyro_level_frame, turn_gravity
from ..pipeline.residual_correlation import newey_west_block, newey_west_meat
from .common import MethodResult
from .steps import STEP_NAMES, Bench
from .tilt_aware import fit_horizontal_soft_iron
from .whitening import fit_offset_with_gravity, whiten, whitening

#: how many standard errors the mean misfit difference of the two hypotheses must reach to decide the z sign: a
#: heuristic bound, not a test's level (the per-sample misfits are correlated, and a model error grows the statistic
#: like sqrt(n) as the noise does not: ``Z_SIGN_CHI2_RATIO`` guards that). On benchmarks/z_sign_grid.py's grid (1904
#: rows, its docstring: tilt 0-10 deg, white and AR(1) noise to phi 0.995, model errors, 500 and 2000 samples): a
#: level vehicle without model error reached |z| 4.05 (260 rows; AR(1) 0.995; the textbook bandwidth 7.7 there),
#: with white noise 2.0; no right recording refused (952), no mirror confirmed.
Z_SIGN_SIGMA = 5.0
#: how many times smaller the preferred hypothesis's chi2/dof must be for the gap to decide the z sign. On the grid a
#: model error gave a significant gap toward the wrong sign (to 12.5 standard errors: the magnetometer turned 2 deg
#: against the accelerometer, circling) at up to 1.26 times, and up to 1.43 at 3.5 standard errors; a level vehicle
#: 0.87-1.18. The mirrors' (no model error): 1.55-1.70 at 0.5 deg of tilt with white noise, 1.23-4.47 at 3 deg with
#: AR(1) 0.99 noise 22 times the bench's variance (the reviewer's 1.77 there, which the old 2 left a note; it is 4.7
#: standard errors, under 5: a note still), 3.7-6.6 at 6 deg. Significant but under this: a note.
Z_SIGN_CHI2_RATIO = 1.5
#: the magnetometer's z axis must point at least this much along the mounted vehicle's vertical (the cosine of 45
#: deg, half way) for this check to judge it: a z axis lying level (a sensor on a side wall) negated is a mirror of
#: the horizontal field, which turns the heading the wrong way round and the gyro's check (``handedness``) decides;
#: the accelerometer sees only a mirror's vertical part. Simulated, z lying level (roll 90 deg), circling at 2 m/s^2
#: (the turn's mean level frame): the right recordings' statistic reached +5.5 and +5.8 in 3 of 40 (seeds 100-119,
#: tilt 1 and 3 deg), the two hypotheses fitting alike to 3 % of chi2; at 45 deg (roll) it stayed below -2.2 (20)
#: (measured with the textbook Newey-West bandwidth, before ``_mean_se``'s; tests/vehicle/test_vehicle_z_sign.py).
Z_AXIS_MIN_VERTICAL = math.cos(math.radians(45.0))
#: the turn's tilt from which the grid refused the mirrors (the note's advice): at 6 deg 134 of 137 (the 3 left with
#: AR(1) 0.99-0.995 noise 22-44 times the bench's variance and a model error), at 10 deg all; at 3 deg 10 of 20 with
#: that noise and no model error, all 26 with the bench's noise or less correlated
TELLS_TILT_DEG = 6.0


@dataclass(frozen=True)
class Reference:
    """What the mounted recordings' z sign is held to: a calibration (the bench's, or turn-only's own fit where there
    is no bench), its field strength and dip, and the raw per-axis noise its misfit is whitened by."""

    offset: np.ndarray
    matrix: np.ndarray
    field_strength: float
    dip_deg: float
    noise_std_raw: float


def check_mounted_z_sign(preps: dict[str, Prepared | None], bench: Bench | None,
                         result: MethodResult, inclination_deg: float | None = None) -> list[str]:
    """Refuse (InputError, one line) mounted recordings (the turn and the vehicle-level pose) whose magnetometer z
    column fits the bench's calibration better negated than as given (``_decide``); a note where the recordings
    cannot tell (no bench dip, no turn with an accelerometer, too level a vehicle, too noisy a turn), with what a
    negated z would cost tilted; nothing where the z sign is confirmed. Turn-only (no bench used) holds the turn to
    its own fit and the site's inclination: there a negated z is one against the accelerometer's (its z offset
    absorbs it as the vehicle hard iron does with a bench); without an accelerometer nothing is said (no tilt to tell
    it by, no tilt-compensated heading made). ``inclination_deg``: the site's model inclination."""
    turn, pose = preps.get("turn"), preps.get("vehicle_level")
    if turn is None and pose is None:
        return []
    if result.method == "turn-only":
        if turn is None or not turn.has_gravity:
            return []
        return _judge(_turn_only_reference(result, inclination_deg), turn, pose, result, None,
                      "the turn's magnetometer z sign is not confirmed against its accelerometer's",
                      "the turn's magnetometer z axis looks negated against its accelerometer's",
                      f"{_AXES_AGREE} or the logger's convention")
    if bench is None:
        return []
    where = f"the mounted recordings' z sign is not confirmed against {STEP_NAMES['bench']}'s"
    if bench.dip_deg is None:
        return [f"{where}: the bench has no accelerometer (no dip to hold them to); {_unconfirmed(None)}"]
    if turn is None or not turn.has_gravity:
        return [f"{where}: no turn with an accelerometer (a still pose fits either z sign with its own offset); "
                f"{_unconfirmed(bench.dip_deg)}"]
    if _z_axis_vertical_share(bench.matrix, turn) < Z_AXIS_MIN_VERTICAL:
        # mostly a mirror of the horizontal field: the heading turns the wrong way round, the gyro's check (above)
        # decides it; what is left here is too small a signature, and the fits' own small asymmetries decided it
        return []
    ref = Reference(bench.offset, bench.matrix, bench.field_strength, float(bench.dip_deg), bench.noise_std_raw)
    return _judge(ref, turn, pose, result, bench, where,
                  "the mounted recordings' magnetometer z axis looks negated against the bench's",
                  f"{_odd_one(bench, inclination_deg)} -- check --axes / the logger's convention (one --axes applies "
                  "to every recording: log them alike, or negate mz in the files that differ)")


def _judge(ref: Reference, turn: Prepared, pose: Prepared | None, result: MethodResult, bench: Bench | None,
           where: str, refused: str, fix: str) -> list[str]:
    """The comparison's verdict: raise InputError (``refused``: what is wrong, ``fix``: what to do), [] where the z
    sign is confirmed, or the note (``where``: what is not confirmed) saying why the recordings cannot tell."""
    check = _SAME_AXES if bench is not None else _AXES_AGREE
    found = _compare(ref, turn, pose, soft_iron="soft_iron_matrix" in result.quality)
    if found is None:
        return [f"{where}: too few usable samples to compare; {_unconfirmed(ref.dip_deg, check)}"]
    z, chi2, _ = found
    verdict = _decide(z, chi2)
    if verdict == "negated":
        raise InputError(
            f"method {result.method}: {refused}: with {'the bench' if bench is not None else 'its own'} calibration "
            f"they fit at chi2/dof {chi2[-1]:.2f} with mz negated against {chi2[1]:.2f} as given ({z:.1f} standard "
            f"errors apart; over {Z_SIGN_SIGMA:g} and {Z_SIGN_CHI2_RATIO:g} times decide): every tilted heading would "
            f"be wrong ({_risk(ref.dip_deg)}); {fix}")
    if verdict == "as given":
        return []
    fits = (f"mz as given and negated fit at chi2/dof {chi2[1]:.2f} and {chi2[-1]:.2f}, {z:+.1f} standard errors "
            f"apart; over {Z_SIGN_SIGMA:g} and {Z_SIGN_CHI2_RATIO:g} times decide")
    if verdict == "small gap":
        return [f"{where}: {fits}: significant, but a gap this small a model error gives (the magnetometer "
                f"rotated against the accelerometer, the vehicle's acceleration); {_unconfirmed(ref.dip_deg, check)}"]
    return [f"{where}: the recordings do not tell it ({fits}; the accelerometer tilts up to {_tilt_deg(turn):.1f} "
            f"deg, the vehicle itself less where it accelerates); {_unconfirmed(ref.dip_deg, check)}"]


def _decide(z: float, chi2: dict[int, float]) -> str:
    """"negated" / "as given" where the gap is significant (over ``Z_SIGN_SIGMA``) and large (the other
    hypothesis's chi2/dof at least ``Z_SIGN_CHI2_RATIO`` times the preferred's), else "small gap" (significant,
    small) or "untold". Symmetric: the mirrored recordings' statistic and ratio are the right ones' turned round,
    and the offsets do not enter (the hard iron each sign needs misled both ways: ``Z_SIGN_CHI2_RATIO``)."""
    if abs(z) <= Z_SIGN_SIGMA:
        return "untold"
    pref, other = (-1, 1) if z > 0 else (1, -1)
    if chi2[other] >= Z_SIGN_CHI2_RATIO * chi2[pref]:
        return "negated" if pref == -1 else "as given"
    return "small gap"


#: the check an unconfirmed z sign asks for, with a bench and without (turn-only)
_SAME_AXES = "check that every recording was logged with the same axes (one --axes applies to all)"
_AXES_AGREE = "check the magnetometer's z axis against the accelerometer's (--axes, --accel-axes)"


def _unconfirmed(dip_deg: float | None, check: str = _SAME_AXES) -> str:
    """What an unconfirmed z sign risks, and the check (one line)."""
    cost = "" if dip_deg is None else f": {_risk(dip_deg)}"
    return ("a magnetometer z column logged negated (another logger's convention) would fit as well, its z offset "
            f"absorbing twice the vertical field, level headings right and tilted ones wrong{cost}; {check}, or "
            f"turn on a slope of {TELLS_TILT_DEG:g} deg or more so the recordings tell it")


def _risk(dip_deg: float) -> str:
    """What a negated z costs at 20 and 30 deg of tilt (``mirror_heading_error_deg``)."""
    e20, e30 = (mirror_heading_error_deg(dip_deg, t) for t in (20.0, 30.0))
    return f"about {e20:.0f} deg of heading error at 20 deg of tilt, {e30:.0f} at 30"


def mirror_heading_error_deg(dip_deg: float, tilt_deg: float, n_yaw: int = 360, n_dir: int = 8) -> float:
    """The worst heading error (deg, over yaw and the tilt's direction) of a calibration fitted with the
    magnetometer's z negated and right at level (its z offset absorbing twice the vertical field), tilted by
    ``tilt_deg`` at a site of dip ``dip_deg``: it reads the field b as J b + 2 F sin(dip) z (J negates z). At the
    simulated site's dip 59.5 deg: 2.2 deg at 10 deg of tilt, 11 at 20, 38 at 30 (about 2 tilt^2 rad)."""
    yaw = np.radians(np.arange(n_yaw) * 360.0 / n_yaw)
    sin_dip, cos_dip = math.sin(math.radians(dip_deg)), math.cos(math.radians(dip_deg))
    worst = 0.0
    for k in range(n_dir):
        a = 2.0 * math.pi * k / n_dir
        pitch, roll = math.radians(tilt_deg) * math.cos(a), math.radians(tilt_deg) * math.sin(a)
        R = R_body_to_ned_from_euler(yaw, np.full_like(yaw, pitch), np.full_like(yaw, roll))
        b = np.einsum("nji,j->ni", R, np.array([cos_dip, 0.0, sin_dip]))
        mirrored = b * np.array([1.0, 1.0, -1.0]) + np.array([0.0, 0.0, 2.0 * sin_dip])
        heading = tilt_compensated_heading(mirrored, math.degrees(pitch), math.degrees(roll)).heading_deg
        worst = max(worst, float(np.max(np.abs(wrap180(heading - np.degrees(yaw))))))
    return worst


def _turn_only_reference(result: MethodResult, inclination_deg: float | None) -> Reference:
    """Turn-only's own fit as the reference: its W has no z-horizontal coupling (``turn_only``), so the negated
    hypothesis reads the same W with its own offset and the two are fitted alike. The raw noise from the fit's
    relative rms residual (the whitening's scale: the statistic and the ratio hardly depend on it)."""
    dip = result.dip_deg if result.dip_deg is not None else inclination_deg
    W = np.asarray(result.matrix, dtype=float)
    rms = float(result.quality.get("rms_residual_rel") or 0.0)
    sigma = max(rms, 1e-6) * result.field_strength / float(np.linalg.norm(W, 2))
    return Reference(np.asarray(result.offset, dtype=float), W, result.field_strength,
                     float(dip if dip is not None else 0.0), sigma)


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


def _compare(ref: Reference | Bench, turn: Prepared, pose: Prepared | None, *, soft_iron: bool = False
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
    W, F, dip, sigma_raw = ref.matrix, ref.field_strength, float(ref.dip_deg or 0.0), ref.noise_std_raw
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
        hard_iron[sign] = float(np.linalg.norm(W @ (o - ref.offset)) / F)
    d = np.sum(misfit[1] ** 2, axis=1) - np.sum(misfit[-1] ** 2, axis=1)
    if not np.isfinite(d).all():
        return None
    # two estimates of the gap's noise, each too high where the other is close (against 20 noise draws of one
    # geometry, benchmarks/z_sign_grid.py --calibrate): the gap's own (which counts the signal's slow variation with
    # the tilt as noise: 43x at 3 deg of white noise) and the noise's part of it, 2 r_p . D of |r_o|^2 - |r_p|^2 =
    # 2 r_p . D + |D|^2 (D = r_o - r_p, p the preferred; it counts what the fitted offsets absorb: 1.4-6x)
    pref = -1 if float(np.mean(d)) > 0 else 1
    se = min(_mean_se(d), _mean_se(2.0 * np.sum(misfit[pref] * (misfit[-pref] - misfit[pref]), axis=1)))
    if not se > 0:
        return None
    return float(np.mean(d)) / se, chi2, hard_iron


def _mean_se(d: np.ndarray) -> float:
    """The standard error of the mean of ``d`` under its correlation in time: Newey-West (Bartlett) with Andrews'
    (1991) AR(1) plug-in bandwidth 1.1447 (a n)^(1/3), a = 4 rho^2 / ((1 - rho)^2 (1 + rho)^2), rho the lag-1
    correlation of ``d`` (clipped to [0, 0.999]), at least the textbook rule's (``newey_west_block``) and at most
    n / 4. The fixed textbook bandwidth (7 lags at 2200 samples) let the statistic's null grow with the noise's
    correlation (level vehicle: |z| to 7.7 at AR(1) 0.995, ``Z_SIGN_SIGMA``'s grid); this one stays within 4.05 (260 rows)."""
    x = d - float(np.mean(d))
    n = x.size
    xx = float(x @ x)
    rho = min(max(float(x[1:] @ x[:-1]) / xx, 0.0), 0.999) if xx > 0 else 0.0
    a = 4.0 * rho * rho / ((1.0 - rho) ** 2 * (1.0 + rho) ** 2)
    lags = int(min(max(1.1447 * (a * n) ** (1.0 / 3.0), newey_west_block(n)), n / 4))
    return math.sqrt(max(float(newey_west_meat(x[:, None], lags)[0, 0]), 0.0)) / n


def _z_axis_vertical_share(matrix: np.ndarray, turn: Prepared) -> float:
    """|cos| of the angle between the magnetometer's raw z axis in the bench's calibrated frame (W's z column: the
    direction a raw z reading adds to the field) and the turn's mean down (its accelerometer's)."""
    axis = matrix[:, 2] / np.linalg.norm(matrix[:, 2])
    down = turn.down_rows[turn.gravity_rows()].mean(axis=0)
    return float(abs(axis @ down) / np.linalg.norm(down))


def _tilt_deg(turn: Prepared) -> float:
    """The turn's largest tilt (95th percentile, deg) of its quasi-static gravity about their mean."""
    d = turn.down_rows[turn.gravity_rows()]
    return float(np.percentile(tilt_deg_about(d, d.mean(axis=0)), 95))


def _misfit(mag: np.ndarray, down: np.ndarray, o: np.ndarray, W: np.ndarray, F: float, dip_deg: float,
            sigma_raw: float, sigma_g: float) -> np.ndarray:
    """Each sample's whitened residuals (n, 2): field strength, and the field along gravity where it is known
    (0 where not)."""
    c = (mag - o) @ W.T
    wts = whitening(c, down, W, sigma_raw, sigma_g)
    has = wts[3]
    g = np.where(has[:, None], down, 0.0)
    e1, e2 = whiten(np.linalg.norm(c, axis=1) - F, np.sum(c * g, 1) - F * math.sin(math.radians(dip_deg)), *wts)
    return np.column_stack([e1, np.where(has, e2, 0.0)])


__all__ = ["Reference", "TELLS_TILT_DEG", "Z_SIGN_CHI2_RATIO", "Z_SIGN_SIGMA", "check_mounted_z_sign",
           "mirror_heading_error_deg"]
