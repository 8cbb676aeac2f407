"""auto's choice among the models the data support (sphere / axis / full / full-accel) and, with the identity check
(``pipeline.identity``), against the input as logged: one held-back criterion that ranks heading.

Where the gyro makes it observable: each usable model refitted on 7 of 10 blocks of consecutive samples (the
identity check's blocks), then on the other 3 the field directions of samples ``kinematic.PAIR_INTERVAL_S`` apart,
carried into one frame by the gyro, must agree (``kinematic.pair_cost``, degrees). Each candidate is scored as auto
would hand it out: a sensor-frame fit with the gyro-measured rotation of its training rows where that is
significant, full-accel with its own magnetometer-to-accelerometer rotation, the input as it stands. Where the
criterion cannot be evaluated, or where it cannot decide (``decidable``: the gyro samples a pair too coarsely, or its
integration's floor is most of what the criterion measures) the choice is as before issue 20: full-accel where its
rotation holds up, else the field-strength BIC.

Without a gyro, with an accelerometer: the same training fits, scored on the held-back quasi-static samples by the
scatter of the angle between the calibrated field and gravity (``dip_cost``: the direction error across the field
in the vertical plane, which ranks the heading error, the horizontal one, where the errors are seen over many
orientations; it sees the magnetometer-to-accelerometer rotation that the field scatter cannot). With fewer than
``DIP_MIN_SAMPLES`` such samples (effective ones: ``dip_n_eff``), or no accelerometer, the choice is as before
(``dip_pick``).
``benchmarks/real/bench_choice.py`` counts, on the BROAD trials, the pairs of models each criterion orders as their
realised heading does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..core.arrays import row_norms
from ..data.preprocess import quasi_static_mask
from ..data.recording import Recording
from ..estimators.base import FitResult
from ..geometry.heading import measured_dip_deg
from . import kinematic
from .identity import held_back_rows

#: auto chooses on the held-back criterion (False: full-accel first, then BIC, as before issue 20)
HELD_BACK_CHOICE = True
#: samples each model is refitted on at most (evenly spaced): on 1e6 rows the identity check's 200,000 made auto
#: 27-37 % slower (three fits instead of one; measured under load)
CHOICE_MAX_SAMPLES = 50_000
#: a richer model must lower the held-back criterion by more than this share to be chosen over the simplest usable
#: one. Set on the tuning set (benchmarks/real/manifest.toml): broad_31's axis fit scored 0.4 % below its sphere
#: while the sphere's heading is 0.1-0.15 deg better; broad_35's magnet phase full 6-7.5 % below sphere and axis
#: with the better heading (5.93 vs 6.07 deg); broad_03's full 17 % below the sphere. broad_09's sphere, 3.8 % below
#: its full fit, is 0.4 deg better with the lag removed (3.65 vs 4.04) and 0.18 worse as applied without it (10.00
#: vs 9.82, of which ~6 deg is the unexported 12 ms lag): the criterion sees time-aligned data (``run``: the refit).
#: Those four are auto's answer with each model as auto hands it out (full with its 2.2 deg gyro-measured
#: rotation), scored as bench_real does (its headline and its lag-removed tables); bench_real's ``full`` column,
#: --model full without that rotation, reads 11.35 and 5.47 (re-measured 2026-12-24)
CHOICE_MIN_GAIN = 0.02
#: the criterion decides only where the gyro samples a pair interval in at least this many steps: each sample stands
#: for the rate over about two sample intervals (the simulator's gyro is the central difference of its sampled
#: attitude; a MEMS gyro's low-pass filter is usually set near half its output rate), and with 3 steps per pair
#: (simulate(300, duration_s=120): 2.5 Hz) that smoothing spans most of the pair: on tilt (+-20 deg) seed 14 a
#: sphere fit then scores below the true calibration with the noise taken out (0.36 deg; full-accel 0.47, the truth
#: 0.49), for 4.9 vs 0.3 deg worst heading at 30 deg tilt, and the same samples with the gyro's true rate choose
#: full-accel. Set on simulation with the tuning set: at N=300 (3 steps) the criterion handed out sphere or axis on
#: 5 of 20 full-sphere seeds (3.3-6.0 deg worst heading at 30 deg tilt) and 2 of 20 tilt seeds (3.9, 5.2 deg) where
#: full-accel reaches 0.1-0.7; at N=1000 (8 steps) every one of the 40 is within 0.45 deg, and on tilt (floor share
#: 0.08-0.10) it agrees with full-accel on all 20; the BROAD tuning trials take 71 steps per pair (70 Hz)
CHOICE_MIN_PAIR_STEPS = 5
#: ... and where the integration's estimated floor (``kinematic.integration_change``) is at most this share of the
#: lowest model's criterion: above it the floor, the same for every model, is most of what the criterion measures,
#: and a wrong model can score below the truth by correlating with it. Set on simulation with the tuning set: the
#: full sphere at N=1000 (8 steps, 8.6 deg per sample) 0.92-0.96, where 3 of 20 seeds got full at up to 0.45 deg
#: worst heading for full-accel's 0.10-0.22; the 67 Hz full sphere of tests/pipeline/test_pipeline_choice.py 0.60,
#: where it ranks soft iron right (the wrong models' criterion 2.7x the right one's); the BROAD tuning trials
#: 0.06-0.27 (broad_31 0.27, broad_09 0.20, broad_01 0.06, broad_03 0.07, broad_35's magnet phase 0.08)
CHOICE_MAX_FLOOR_SHARE = 0.75
#: without a gyro, auto chooses on the held-back dip criterion (``dip_cost``; False: full-accel first, then BIC)
DIP_CHOICE = True
#: a richer model must lower the held-back dip criterion by more than this share to be chosen over the simplest usable
#: one (the rule of CHOICE_MIN_GAIN). Set on the tuning set with the gyro column removed (benchmarks/real/
#: bench_choice.py): broad_09's axis fit scored 2.6 % below its sphere with 0.76 deg worse heading (10.93 vs 10.17),
#: broad_35's magnet phase full 1.4 % below for 0.18 deg worse, broad_03's full 0.02 % below for 0.10 deg better;
#: 0.05 is a round share clear of 2.6 %. On simulation (simulate(2000), full sphere and +-20 deg tilt, 0 and
#: 3 deg mounting rotation, seeds 0-5, no gyro) auto takes full-accel on all 24 (the truth's model, or at 0 deg
#: mounting equivalent to it); on the 16 where other models are usable its criterion is 31-82 % below every
#: other's
DIP_MIN_GAIN = 0.05
#: the dip criterion decides only over at least this many effective quasi-static held-back samples (``dip_n_eff``:
#: the count over the AR(1) inflation of the best-scoring model's dip deviations: samples at rest at one orientation
#: share one error). The best model's, the nearest the noise: a wrong model's error is a smooth function of
#: orientation, autocorrelated along any continuous motion however well it covers the sphere (simulate(2000,
#: misalignment_deg=3): 10-21 for the sensor-frame fits, 555-600 for full-accel, 600 rows). Derived from the margin:
#: the std of n_eff samples is uncertain by ~1/sqrt(2 n_eff) of itself, at most DIP_MIN_GAIN where
#: n_eff >= 1 / (2 DIP_MIN_GAIN^2) = 200. Every model's std is read on the same samples (the same noise and
#: orientations), so the error of their ratio is below either's: one own standard error per margin is the loosest
#: floor that keeps the rule from choosing on noise. At the old floor, 20 rows, the margin was a third of it:
#: simulate(80, misalignment_deg=3, with_gyro=False) tilt seed 0 chose a sphere (3.8 deg realised heading error, 1.4
#: predicted) where the rule before refuses, sphere seed 1 axis (4.03 deg) for full (3.84). DIP_MIN_GAIN / 2 would
#: need 800, which only broad_05 and broad_09 reach. BROAD without the gyro: broad_31 101, broad_30 144 (these two now
#: as before), broad_24 236, broad_01 236, broad_03 258, broad_02 300, ckexplorer 320, broad_09 1114, broad_05 1194;
#: a 24-shot fixture holds ~4 rows (magcal_fixture_ab: the choice stays as before)
DIP_MIN_SAMPLES = round(1.0 / (2.0 * DIP_MIN_GAIN ** 2))


@dataclass
class Choice:
    """The model chosen, the figures for quality, and the fits on the training rows (which the identity check,
    refitting the chosen model on the same rows, reuses rather than fitting again)."""

    chosen: str
    figures: dict
    train: np.ndarray | None = None
    fits: dict[str, FitResult] = field(default_factory=dict)
    frame: kinematic.GyroFrame | None = None
    #: whether ``frame`` was made (it is None also where the gyro cannot carry the held-back pairs: made once)
    frame_made: bool = False
    #: id(fit) -> (fit, its gyro-measured training rotation or None): ``handed_out`` measures it once per fit
    rotations: dict = field(default_factory=dict)
    #: the held-back quasi-static rows (``_held_back_static``: made once)
    static_test: np.ndarray | None = None

    def refit(self, name: str, rows: np.ndarray, fit: Callable[[np.ndarray], FitResult]) -> FitResult:
        """The training fit of ``name`` where ``rows`` are the training rows, else ``fit(rows)``."""
        if name in self.fits and self.train is not None and np.array_equal(rows, self.train):
            return self.fits[name]
        return fit(rows)


def training_rows(n: int, max_samples: int = CHOICE_MAX_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """(training rows, held-back rows): evenly spaced, at most ``max_samples``, the held-back blocks of
    ``identity.held_back_rows`` (the identity check's rows where n <= CHOICE_MAX_SAMPLES, so it reuses the fit)."""
    used = np.zeros(n, dtype=bool)
    used[::max(1, math.ceil(n / max_samples))] = True
    test = held_back_rows(n)
    return ~test & used, test & used


def _frame(made: Choice, rec: Recording) -> kinematic.GyroFrame | None:
    if not made.frame_made and kinematic.usable(rec):
        made.frame, made.frame_made = kinematic.gyro_frame(rec, held_back_rows(len(rec))), True
    return made.frame


def handed_out(made: Choice, rec: Recording, fit: FitResult | None) -> Callable[[np.ndarray], np.ndarray]:
    """``calibrate(mag)`` of a training fit as auto would hand it out on ``rec`` (None: the input as logged): a
    sensor-frame fit with the gyro-measured rotation of its training rows where that is significant (where there is
    a gyro), every other fit as it is. The rotation is measured once per fit (``Choice.rotations``)."""
    if fit is None:
        return lambda mag: mag
    if fit.frame != "sensor" or not kinematic.usable(rec):
        return fit.calibrated
    cached = made.rotations.get(id(fit))
    if cached is None:   # the entry holds the fit: its id is not reused while the entry stands
        train = ~held_back_rows(len(rec)) if made.train is None else made.train
        cached = made.rotations[id(fit)] = (fit, kinematic.training_rotation(rec, fit.calibrated, train))
    R = cached[1]
    if R is None:
        return fit.calibrated
    return lambda mag: fit.calibrated(mag) @ R   # b_body = R^T b, row-wise (kinematic.rotated_fit)


def held_back_cost(made: Choice, rec: Recording, fit: FitResult | None) -> float:
    """The held-back criterion (deg) of a fit on the training rows (None: the input as logged), as auto would hand
    it out; NaN where the gyro cannot evaluate it."""
    frame = _frame(made, rec)
    if frame is None:
        return float("nan")
    return kinematic.pair_cost(frame, handed_out(made, rec, fit)(rec.mag[frame.rows]))


def _held_back_static(made: Choice, rec: Recording) -> np.ndarray:
    """The held-back rows (``training_rows``) where the accelerometer measures gravity alone (``quasi_static_mask``)."""
    if made.static_test is None:
        _, test = training_rows(len(rec))
        made.static_test = test & quasi_static_mask(rec) if rec.accel_mps2 is not None else np.zeros(len(rec), bool)
    return made.static_test


def dip_cost(made: Choice, rec: Recording, fit: FitResult | None) -> float:
    """The held-back dip criterion (deg): the standard deviation of the dip angle (``measured_dip_deg``) of a training
    fit as auto would hand it out (``handed_out``; None: the input as logged), over the held-back quasi-static
    samples; NaN with fewer than DIP_MIN_SAMPLES of them.

    Why it ranks heading. At rest the field's angle to gravity is the site's dip whatever the orientation, so what
    varies is the calibration's error (with the sensors' noise, the same for every fit). A direction error of the
    calibrated field has two components across it: one in the vertical plane through the field (it changes the dip)
    and one horizontal (it changes the heading, by that component over cos(dip)). Hard iron, soft iron and a
    magnetometer-to-accelerometer rotation, seen over many orientations, put the same share in each (a rotation of
    the error into random orientations is isotropic across the field), so the heading error's RMS is about the dip
    std / cos(dip), the same factor for every fit of one recording: the ranking needs no conversion. The field
    scatter sees the third, radial component, which a rotation does not change; the dip sees the rotation that a
    heading tilt-compensated by the accelerometer suffers from. Held back: full-accel fits that rotation to the same
    angle on its training rows, where it would score itself.

    What it ranks is heading as seen through the recording's own, uncalibrated accelerometer: gravity is taken as
    it measures it. An accelerometer bias tilts that gravity, and full-accel fits a rotation that follows it, so with
    a bias the criterion prefers full-accel where the true attitude says sphere (tests/pipeline/test_choice_dip.py:
    0.3 m/s^2, no mounting rotation: heading 1.72 deg through the true attitude against the sphere's 0.68, and
    0.74 against 1.80 tilt-compensated by the same biased accelerometer, which is what the device computes). No
    guard is applied: over the attitudes seen, the bias's tilt error is close to a rotation, which the fit cannot
    tell from a mounting one."""
    return _dip_std(_held_back_dips(made, rec, fit))


def _dip_std(dip: np.ndarray | None) -> float:
    return float("nan") if dip is None else float(np.std(dip))


def _held_back_dips(made: Choice, rec: Recording, fit: FitResult | None) -> np.ndarray | None:
    """The finite dip angles (deg) of ``dip_cost``, in time order; None with fewer than DIP_MIN_SAMPLES rows."""
    rows = _held_back_static(made, rec)
    if rec.accel_mps2 is None or int(rows.sum()) < DIP_MIN_SAMPLES:
        return None
    dip = measured_dip_deg(handed_out(made, rec, fit)(rec.mag[rows]), rec.accel_mps2[rows])
    return dip[np.isfinite(dip)]


def dip_n_eff(made: Choice, rec: Recording, fit: FitResult | None) -> float:
    """The effective number of held-back dip samples of a fit: their count over the AR(1) inflation (1 + rho) /
    (1 - rho) of its dip deviations (rho their lag-1 autocorrelation, clipped to [0, 0.999]): consecutive samples
    at rest at one orientation carry one calibration error, not many. NaN where ``dip_cost`` is."""
    return _n_eff(_held_back_dips(made, rec, fit))


def _n_eff(dip: np.ndarray | None) -> float:
    if dip is None or dip.size < 2:
        return float("nan")
    r = dip - dip.mean()
    den = float(np.sum(r * r))
    rho = float(np.clip(np.sum(r[1:] * r[:-1]) / den, 0.0, 0.999)) if den > 0 else 0.0
    return dip.size * (1.0 - rho) / (1.0 + rho)


def scatter_cost(made: Choice, rec: Recording, fit: FitResult | None) -> float:
    """The held-back field scatter, std|b| / mean|b| over every held-back row, as an angle (deg; 1 = 1 rad): the
    radial component of the calibration's error (``dip_cost``), which ranks the direction errors only where they
    come with a radial one (not a rotation). Its heading equivalent is it over cos(dip), the same for every fit."""
    _, test = training_rows(len(rec))
    r = row_norms(handed_out(made, rec, fit)(rec.mag[test]))
    return float(np.degrees(np.std(r) / np.mean(r)))


def simplest_unless(names: list[str], costs: dict[str, float], min_gain: float) -> str:
    """The simplest of ``names`` unless the one of lowest held-back ``costs`` lowers it by more than ``min_gain``
    (a share): a richer model's parameters have to earn their place. Against the simplest only, not step by step:
    with each richer model measured against the next simpler one kept, ckexplorer without a gyro takes full (dip
    9 % below the sphere) over full-accel (2.8 % below full, 12 % below the sphere), and bench_real's ckexplorer
    reads 2.32 deg for 2.22, so the step-by-step rule is not used."""
    simplest = min(names, key=lambda n: _PARAMS[n])
    best = _lowest(names, costs)
    return best if 1.0 - costs[best] / costs[simplest] > min_gain else simplest


def _lowest(names: list[str], costs: dict[str, float]) -> str:
    """The model of lowest held-back cost, the simpler of a tie."""
    return min(names, key=lambda n: (costs[n], _PARAMS[n]))


def dip_pick(costs: dict[str, float], n_eff_of: Callable[[str], float]) -> tuple[str | None, float | None]:
    """(the model the held-back dip rule takes among the usable models of ``costs``, their ``dip_cost``; the
    effective sample count of the lowest-cost model's dips, ``n_eff_of(name)``: ``dip_n_eff``): the simplest unless
    the lowest lowers the criterion by more than DIP_MIN_GAIN (``simplest_unless``). (None, None) where a cost is not
    finite and positive, (None, n_eff) where n_eff is below DIP_MIN_SAMPLES: the rule cannot decide."""
    if not all(math.isfinite(c) and c > 0 for c in costs.values()):
        return None, None
    n_eff = n_eff_of(_lowest(list(costs), costs))
    if not n_eff >= DIP_MIN_SAMPLES:
        return None, n_eff
    return simplest_unless(list(costs), costs, DIP_MIN_GAIN), n_eff


def _by_dip(rec: Recording, names: list[str], refit: Callable[[str, np.ndarray], FitResult], default: str,
            before: dict) -> Choice:
    """Without a gyro: the choice on the held-back dip criterion (``dip_cost``) where it can be evaluated, else
    ``before`` (full-accel first, then BIC): the simplest usable model unless the best lowers the criterion by more
    than DIP_MIN_GAIN."""
    train, _ = training_rows(len(rec))
    made = Choice(default, before, train)
    if not DIP_CHOICE or rec.accel_mps2 is None:
        return made
    n = int(_held_back_static(made, rec).sum())
    if n < DIP_MIN_SAMPLES:
        made.figures = {**before, "why": f"{n} quasi-static held-back samples, fewer than the {DIP_MIN_SAMPLES} the "
                        "held-back dip criterion needs"}
        return made
    made.fits = {name: refit(name, train) for name in names}
    dips = {name: _held_back_dips(made, rec, fit) for name, fit in made.fits.items()}   # once per fit
    costs = {name: _dip_std(dip) for name, dip in dips.items()}
    best, n_eff = dip_pick(costs, lambda name: _n_eff(dips[name]))
    if n_eff is None:
        made.figures = {**before, "dip_cost_deg": costs,
                        "why": "the held-back dip criterion could not be evaluated for every model"}
        return made
    if best is None:
        made.figures = {**before, "dip_cost_deg": costs, "n_dip_samples": n, "n_eff_dip_samples": n_eff,
                        "why": f"{n} quasi-static held-back samples count as {n_eff:.0f} independent ones, fewer than "
                        f"the {DIP_MIN_SAMPLES} the held-back dip criterion needs to resolve its "
                        f"{DIP_MIN_GAIN:.0%} margin"}
        return made
    made.chosen = best
    made.figures = {"criterion": "held-back dip", "chosen": best, "by_bic": before["by_bic"], "default": default,
                    "dip_cost_deg": costs, "n_dip_samples": n, "n_eff_dip_samples": n_eff}
    return made


def heading_cost(made: Choice, rec: Recording) -> Callable[[FitResult | None], float] | None:
    """The criterion for the identity check, or None where there is no gyro to evaluate it."""
    if not (HELD_BACK_CHOICE and kinematic.usable(rec)):
        return None
    return lambda fit: held_back_cost(made, rec, fit)


def identity_gate(made: Choice, rec: Recording) -> Callable[[dict[str, float], FitResult], dict] | None:
    """The gate (``decidable``) for the identity check: ``gate(costs, fit)`` for the criterion of the fit and of the
    input as logged; None where ``heading_cost`` is None."""
    if heading_cost(made, rec) is None:
        return None
    return lambda costs, fit: decidable(rec, made, costs, fit)


def by_heading(rec: Recording, names: list[str], bic: dict[str, float],
               refit: Callable[[str, np.ndarray], FitResult], default: str) -> Choice:
    """The choice among ``names`` (usable models); ``default`` where the criterion cannot decide. ``refit(name,
    rows)`` fits a model on the rows given (without a fixed field strength: the criterion sees directions only)."""
    if len(names) == 1:
        return Choice(names[0], {"criterion": "the only model supported", "chosen": names[0]})
    by_bic = min(names, key=lambda n: bic[n])
    if not kinematic.usable(rec):
        return _by_dip(rec, names, refit, default,
                       {"criterion": "full-accel first, then BIC", "chosen": default, "by_bic": by_bic})
    train, _ = training_rows(len(rec))
    made = Choice(default, {}, train)
    if _frame(made, rec) is None:   # no held-back pair: no criterion to evaluate, no model fitted for one (the
        made.fits = {default: refit(default, train)}   # identity check reuses the chosen model's)
        costs = {name: float("nan") for name in names}
    else:
        made.fits = {name: refit(name, train) for name in names}
        costs = {name: held_back_cost(made, rec, fit) for name, fit in made.fits.items()}
    if not all(math.isfinite(c) and c > 0 for c in costs.values()):
        made.figures = {"criterion": "full-accel first, then BIC", "chosen": default, "by_bic": by_bic,
                        "heading_cost_deg": costs,
                        "why": "the held-back heading criterion could not be evaluated for every model"}
        return made
    gate = decidable(rec, made, costs, made.fits[default])
    if not gate["open"]:
        made.figures = {"criterion": "full-accel first, then BIC", "chosen": default, "by_bic": by_bic,
                        "heading_cost_deg": costs, "gate": gate, "why": gate["why"]}
        return made
    best = simplest_unless(names, costs, CHOICE_MIN_GAIN)
    made.chosen = best
    made.figures = {"criterion": "held-back heading", "chosen": best, "by_bic": by_bic, "default": default,
                    "heading_cost_deg": costs, "pair_interval_s": kinematic.PAIR_INTERVAL_S, "gate": gate}
    return made


def decidable(rec: Recording, made: Choice, costs: dict[str, float], fit: FitResult) -> dict:
    """Whether the held-back criterion can decide between the candidates of ``costs`` on this recording (``open``),
    with its figures: the gyro's steps per pair (``CHOICE_MIN_PAIR_STEPS``) and the integration's floor, measured on
    ``fit``'s held-back field directions, against the lowest criterion (``CHOICE_MAX_FLOOR_SHARE``); ``why`` where it
    cannot. The model choice and the identity check (``identity_gate``) are gated by it."""
    frame = _frame(made, rec)
    if frame is None:
        return {"open": False, "why": "the gyro cannot carry the held-back pairs into one frame"}
    steps = kinematic.pair_steps(frame)
    floor = kinematic.integration_change(rec, frame, fit.calibrated(rec.mag[frame.rows]))
    share = floor / min(costs.values())
    out = {"pair_steps": steps, "integration_change_deg": floor, "floor_share": share, "open": False}
    if not math.isfinite(share):
        why = "too few held-back pairs to estimate the gyro integration's floor"
    elif steps < CHOICE_MIN_PAIR_STEPS:
        why = (f"the gyro samples each {kinematic.PAIR_INTERVAL_S:g} s pair in {steps} steps (fewer than "
               f"{CHOICE_MIN_PAIR_STEPS}): its samples, each the rate over about two of them, cannot carry the field "
               "between readings precisely enough to rank the models")
    elif share > CHOICE_MAX_FLOOR_SHARE:
        why = (f"integrating the gyro on every other sample moves the held-back field directions by {floor:.2g} deg, "
               f"{share:.0%} of the best candidate's {min(costs.values()):.2g} deg (more than "
               f"{CHOICE_MAX_FLOOR_SHARE:.0%}): the gyro's integration, not the calibration, is most of what it measures")
    else:
        return {**out, "open": True, "why": ""}
    return {**out, "why": "the held-back heading criterion cannot decide here: " + why}


#: parameters of each model (the order of simplicity)
_PARAMS = {"minmax": 6, "sphere": 4, "axis": 7, "full": 10, "full-accel": 13}


def note(figures: dict) -> str | None:
    """Why auto chose its model where the held-back criterion overruled the choice without it, or why the criterion
    was not used where the gate (``decidable``) closed it."""
    if figures.get("gate") and not figures["gate"]["open"]:
        return (f"auto: {figures['why']}; the {figures['chosen']} model is chosen as without it (full-accel where "
                "its rotation holds up, else BIC)")
    if figures.get("criterion") == "held-back dip" and figures["chosen"] != figures["default"]:
        costs = ", ".join(f"{n} {c:.3g}" for n, c in figures["dip_cost_deg"].items())
        return (f"auto: the {figures['chosen']} model was chosen over {figures['default']} because its field keeps "
                f"a steadier angle to gravity on {figures['n_dip_samples']} held-back quasi-static samples (dip "
                f"std, deg: {costs}), which ranks heading where BIC sees only the field strength")
    if figures.get("criterion") != "held-back heading" or figures["chosen"] == figures["default"]:
        return None
    costs = ", ".join(f"{n} {c:.3g}" for n, c in figures["heading_cost_deg"].items())
    return (f"auto: the {figures['chosen']} model was chosen over {figures['default']} because its field directions "
            f"agree better with the gyro on held-back samples (RMS angle between readings "
            f"{figures['pair_interval_s']:g} s apart, deg: {costs}), which ranks heading where BIC sees only the "
            "field strength")


__all__ = ["HELD_BACK_CHOICE", "CHOICE_MAX_SAMPLES", "CHOICE_MIN_GAIN", "CHOICE_MIN_PAIR_STEPS",
           "CHOICE_MAX_FLOOR_SHARE", "DIP_CHOICE", "DIP_MIN_SAMPLES", "DIP_MIN_GAIN", "Choice", "training_rows",
           "handed_out", "held_back_cost", "simplest_unless", "dip_pick", "dip_cost", "dip_n_eff", "scatter_cost",
           "heading_cost", "identity_gate", "by_heading", "decidable", "note"]
