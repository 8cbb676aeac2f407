"""Readings given in a unit a power of ten off (``apply``, ``heading``): the unit that fits is named, in one line.

Each check is on the calibrated readings ``c = W (x - o)`` (``x``: the readings converted from the unit they were
said to be in). Read in the right unit they lie on a sphere of the site's field around the origin. Read in a unit
``m`` times too small (uT given as mgauss: m = 10), ``c = b / m - (1 - 1/m) W o``: a sphere ``m`` times smaller
around ``q_m = -(1 - 1/m) W o``; every power of ten puts the centre elsewhere on the line through ``W o``.

1. The magnitude (``_magnitude_off``), when the median ``|c|`` is outside the calibration's MAGNITUDE_RATIO_RANGE:
   a unit in which the readings calibrate inside it is named when its sphere fits them no worse than the stated
   unit's (UNIT_MISFIT_RATIO) and its centre is the stated one's (within its shell: a small hard iron, such as the
   maker-calibrated BROAD trials') or is told apart by readings that move well above its misfit. Otherwise
   ``Calibration.check_magnitude`` refuses the magnitude without a name (a sensor at rest fits every centre alike).
2. The free sphere (``_free_sphere_off``), the magnitude passing: a sphere (free centre and radius) fitted to the
   calibrated readings, refused when it is a thin shell seen over a wide cap (``_shell_seen_over_an_arc``) and its
   radius lies far outside any field on Earth (below half its lowest, above twice its highest): it sees readings no
   unit of this calibration explains too (static-shot sets over many attitudes, magcal_fixture_ab). Its radius's
   standard error (``fitted_sphere``, "3 standard errors") assumes independent readings and the algebraic fit is
   biased on a partial arc (reviewer3: broad_27 under broad_03's calibration, read in mgauss, fits r = 5.50 +- 0.079
   uT for a true 44 uT sphere): a guard against an undetermined fit, not a significance test; it needs directions
   over an evenly filled cap of about 49 deg half-angle (``MIN_DIRECTION_SPREAD``), which hand-held recordings
   mostly do not fill (the BROAD trials read in mgauss with a hard iron 1-2 fields: 0 of 15 refused, reviewer3).
3. The centre (``_centre_off``), the magnitude passing: with a hard iron about the size of the field, readings 10x
   or 100x too small calibrate to about ``q_m``, ``|q_m| ~ F``, but turn about ``q_m``, not the origin. Each unit
   fixes its own centre, so the units are compared on the same readings by their radial misfit about it (robust std
   of the distance): the stated unit is refused when another fits UNIT_MISFIT_RATIO times better, gives a field of
   the calibration's size as a thin shell (MAX_SHELL_SPREAD), and the readings move well above its misfit in every
   direction (MIN_THICKNESS_OVER_MISFIT: at rest, in a flat patch or a level turn no centre is told from another,
   whatever the noise or disturbance).

Measured (the 13 BROAD trials, each given a hard iron of 0.4-2.5 fields in 25 random directions, calibrated by its
own fit and by broad_03's): read in the right unit none of 650 refused (the best other unit fits at most 0.65 times
as well, broad_35, tuning set; judging set at most 0.58); read 10x or 100x too small where the magnitude check
passes them, 742 of 980 refused naming the right unit (the free sphere alone: 0), 742 of the 745 on the trials that
rotate; the three trials without rotation (broad_11, broad_16 translation, broad_27 translation beside a vibrating
phone) pass unseen, the magnitude check all they get. Over hard irons of 0-6 fields and every pair of uT, gauss,
mgauss and nT (12 hard irons per trial), 1440 of 1872 misread cases are named, none with a wrong unit; 375 are
refused unnamed by the magnitude check; 57, all on the three trials without rotation, pass unseen.

An interference (current) term is left in ``c`` as applied: the centres are those of the readings it corrected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.limits import EARTH_FIELD_UT
from ..core.units import FIELD_UNITS_UT, normalise_unit
from .calibration import MAGNITUDE_RATIO_RANGE, Calibration

#: a fitted radius beyond these (uT) is no field on Earth: half the lowest, twice the highest of EARTH_FIELD_UT
FAR_OUTSIDE_EARTH_UT = (EARTH_FIELD_UT[0] / 2.0, EARTH_FIELD_UT[1] * 2.0)
#: standard errors the radius must be beyond the limit by: a guard against an undetermined fit, not a significance
#: test (serially correlated readings, a biased fit on partial arcs: module docstring)
RADIUS_SIGMAS = 3.0
#: the sphere must be a thin shell seen over a cap, not a ring: the robust std of the radial residual at most this
#: share of the radius; the directions from its centre with a mean at most this long and a spread (smallest
#: eigenvalue of their mean outer product) at least this in every direction: an evenly filled cap of half-angle 49
#: deg or more ((2 - c - c^2) / 6 >= 0.15, c = cos(half-angle) <= 0.66), which static-shot sets reach and real
#: hand-held recordings mostly do not (module docstring). A cloud
#: of noise (a sensor at rest) fits a small sphere well determined, but as a ball, not a shell; a level turn at high
#: dip is a small ring of noise, whose points fit a sphere of the ring's radius through its centre, but as a ring:
#: noise sigma / ring radius above 0.17 fails the spread, below 0.1 passes it only as a thin ring, which fails it too
MAX_SHELL_SPREAD = 0.10
MAX_MEAN_DIRECTION = 0.95
MIN_DIRECTION_SPREAD = 0.15
#: and the points must be thick in every direction against their misfit (smallest principal std at least this many
#: times the radial residual's): curvature seen above the noise; a wobbling sensor at high dip is a flat patch of
#: noise, which a sphere through it fits as tightly as the patch is thick
MIN_THICKNESS_OVER_MISFIT = 3.0
#: the stated unit is refused when another unit's radial misfit about its centre is this many times smaller: the
#: mirror of the worst seen the other way on the tuning recordings (broad_35 read in its right unit with a hard
#: iron: the best other unit fitted 0.65 times as well, 1 / 0.65 = 1.5; module docstring)
UNIT_MISFIT_RATIO = 1.5
#: below this many readings no sphere is fitted
MIN_READINGS = 10
#: at most this many readings are fitted (every k-th): the radius is as well determined and the check stays cheap
MAX_FIT_READINGS = 20_000


def fitted_sphere(points: np.ndarray) -> tuple[float, float, np.ndarray]:
    """(radius, its standard error, centre) of the least-squares sphere |p|^2 = 2 c.p + k through ``points``
    (N, 3); the error is inf when the points do not determine a sphere (a circle, a point)."""
    design = np.column_stack([2.0 * points, np.ones(len(points))])
    target = np.sum(points ** 2, axis=1)
    solution, _, rank, _ = np.linalg.lstsq(design, target, rcond=None)
    centre, k = solution[:3], float(solution[3])
    r2 = k + float(centre @ centre)
    if rank < 4 or r2 <= 0 or len(points) <= 4:
        return math.sqrt(max(r2, 0.0)), math.inf, centre
    radius = math.sqrt(r2)
    residual = target - design @ solution
    variance = float(residual @ residual) / (len(points) - 4)
    normal = design.T @ design
    if np.linalg.cond(normal) > 1e12:
        return radius, math.inf, centre
    covariance = variance * np.linalg.inv(normal)
    gradient = np.concatenate([centre / radius, [0.5 / radius]])
    return radius, math.sqrt(max(float(gradient @ covariance @ gradient), 0.0)), centre


def misread_unit(calibration: Calibration, calibrated: np.ndarray, units: str) -> str | None:
    """A one-line reason (naming the unit that fits, or the fix) when the calibrated readings ``calibrated`` (N, 3;
    read in ``units``, converted into the calibration's and calibrated) show they are not in ``units`` (module
    docstring: the magnitude, the free sphere, the centre); None when they do not or cannot tell (a sensor at rest or
    moved without rotation, a level turn; a magnitude outside the range that no unit explains, which
    ``Calibration.check_magnitude`` then refuses), or when the calibration or the readings are in raw counts (no
    size in uT). Run it before ``check_magnitude``: it names the unit where that check cannot."""
    to_ut = FIELD_UNITS_UT[calibration.units]
    stated = normalise_unit(units)
    size = FIELD_UNITS_UT[stated]
    if to_ut is None or size is None:
        return None
    points = np.asarray(calibrated, dtype=np.float64)
    points = points[np.all(np.isfinite(points), axis=1)]
    points = points[::max(1, math.ceil(len(points) / MAX_FIT_READINGS))]
    if len(points) < MIN_READINGS:
        return None
    # every other unit with a size: the factor its readings are larger by than the stated unit's (uT for mgauss: 10)
    others = [(name, size_u / size) for name, size_u in FIELD_UNITS_UT.items() if size_u is not None and name != stated]
    if not _plausible(float(np.median(np.linalg.norm(points, axis=1))) / calibration.field_strength):
        return _magnitude_off(calibration, points, stated, others)   # None: check_magnitude refuses it unnamed
    return _free_sphere_off(calibration, points, stated, to_ut, size) or _centre_off(calibration, points, stated,
                                                                                      others)


@dataclass(frozen=True)
class _Unit:
    """Another unit the readings may be in, seen as the calibrated readings' sphere about the centre it implies."""

    name: str
    #: how many times larger its readings are than the stated unit's (uT for mgauss: 10)
    factor: float
    #: |centre| and the readings' median distance from it, in the calibration's units as calibrated in the stated one
    offset: float
    radius: float
    #: robust std of the readings' distance from the centre
    misfit: float

    def field_ratio(self, calibration: Calibration) -> float:
        """The calibrated field, read in this unit, over the calibration's."""
        return self.factor * self.radius / calibration.field_strength


def _other_units(calibration: Calibration, points: np.ndarray, others: list[tuple[str, float]]) -> list[_Unit]:
    """Every other unit in which the readings calibrate to a field of the calibration's size as a thin shell: read
    ``factor`` times larger they calibrate to W (factor x - o) = factor (c - q), q = -(1 - 1/factor) W o."""
    wo = calibration.matrix @ calibration.offset
    found = []
    for name, factor in others:
        centre = -(1.0 - 1.0 / factor) * wo
        unit = _Unit(name, factor, float(np.linalg.norm(centre)), *_radial_misfit(np.linalg.norm(points - centre,
                                                                                               axis=1)))
        if _plausible(unit.field_ratio(calibration)) and unit.misfit <= MAX_SHELL_SPREAD * unit.radius:
            found.append(unit)
    return found


def _thickness(points: np.ndarray) -> float:
    """The readings' smallest principal std: how far they move in every direction."""
    return math.sqrt(max(float(np.linalg.eigvalsh(np.cov(points.T))[0]), 0.0))


def _plausible(ratio: float) -> bool:
    return MAGNITUDE_RATIO_RANGE[0] <= ratio <= MAGNITUDE_RATIO_RANGE[1]


def _magnitude_off(calibration: Calibration, points: np.ndarray, stated: str,
                   others: list[tuple[str, float]]) -> str | None:
    """The unit that fits a magnitude outside the calibration's range: one whose sphere fits the readings no worse than
    the stated unit's (UNIT_MISFIT_RATIO) and whose centre is the stated one's (within its shell) or told apart from
    it by readings that move well above its misfit; None when no unit is named (Calibration.check_magnitude refuses
    the magnitude without one)."""
    distance = np.linalg.norm(points, axis=1)
    ratio = float(np.median(distance)) / calibration.field_strength
    misfit, thickness = _radial_misfit(distance)[1], _thickness(points)
    fits = sorted((u.misfit, u.name, u.field_ratio(calibration)) for u in _other_units(calibration, points, others)
                  if u.misfit <= UNIT_MISFIT_RATIO * misfit
                  and (u.offset <= MAX_SHELL_SPREAD * u.radius or thickness >= MIN_THICKNESS_OVER_MISFIT * u.misfit))
    if not fits:
        return None
    _, name, fitted = fits[0]
    return (f"the calibrated field is {ratio:.3g} times the expected {calibration.field_strength:.4g} "
            f"{calibration.units} (the calibration's field strength): the readings are not in {stated}; read in "
            f"{name} they calibrate to {fitted:.2f} times it: pass --units {name}")


def _centre_off(calibration: Calibration, points: np.ndarray, stated: str,
                others: list[tuple[str, float]]) -> str | None:
    """A magnitude within the range, but the readings turn about another unit's centre (module docstring). Only
    units the readings would be too small in (factor > 1: a hard iron ~ the field hides them) are candidates: with the
    magnitude within range, readings truly in a smaller unit would need |W (x - o)| ~ F / factor, which no turning
    sensor gives, and their centre, ~(1 / factor) |W o| away, makes the "sphere" a plane across W o whose misfit is
    small wherever the readings turn mostly about that direction (a review refused correct uT input of a raw sensor's
    60 s, a hard iron of ~1 field, as "pass --units nT", then nT as "near zero")."""
    misfit = _radial_misfit(np.linalg.norm(points, axis=1))[1]
    thickness = _thickness(points)
    larger = [(name, factor) for name, factor in others if factor > 1.0]
    fits = sorted((u.misfit, u.name, u.offset, u.field_ratio(calibration))
                  for u in _other_units(calibration, points, larger)
                  if thickness >= MIN_THICKNESS_OVER_MISFIT * u.misfit and misfit > UNIT_MISFIT_RATIO * u.misfit)
    if not fits:
        return None
    other_misfit, name, offset, fitted = fits[0]
    units, times = calibration.units, misfit / other_misfit if other_misfit > 0 else math.inf
    return (f"the readings are not in {stated}: calibrated in {stated} they turn about a point {offset:.3g} {units} "
            f"from the origin (radial scatter {other_misfit:.3g} {units}), not about the origin (scatter "
            f"{misfit:.3g} {units}, {times:.3g} times more); read in {name} they calibrate to "
            f"{fitted:.2f} times the calibration's field of {calibration.field_strength:.4g} {units}: pass --units "
            f"{name}")


def _radial_misfit(distance: np.ndarray) -> tuple[float, float]:
    """(median distance, robust std of the distances about it)."""
    middle = float(np.median(distance))
    return middle, 1.4826 * float(np.median(np.abs(distance - middle)))


def _free_sphere_off(calibration: Calibration, points: np.ndarray, stated: str, to_ut: float,
                     size: float) -> str | None:
    radius, error, centre = fitted_sphere(points)
    if not (math.isfinite(error) and radius > 0 and _shell_seen_over_an_arc(points - centre, radius)):
        return None
    low, high = FAR_OUTSIDE_EARTH_UT
    r_ut, e_ut = radius * to_ut, error * to_ut
    if not (r_ut + RADIUS_SIGMAS * e_ut < low or r_ut - RADIUS_SIGMAS * e_ut > high):
        return None
    factor = calibration.field_strength / radius
    words = (f"the calibrated readings turn on a sphere of radius {r_ut:.3g} uT ({1 / factor:.2g} times the "
             f"calibration's field of {calibration.field_strength * to_ut:.3g} uT), far outside any field on Earth "
             f"({EARTH_FIELD_UT[0]:g}-{EARTH_FIELD_UT[1]:g} uT): the readings are not in {stated}")
    fits = [(abs(math.log(size_u / size / factor)), name) for name, size_u in FIELD_UNITS_UT.items()
            if size_u is not None and name != stated and _plausible(size_u / size / factor)]
    if fits:
        return words + f"; they fit it in {min(fits)[1]}: pass --units {min(fits)[1]}"
    return words + "; check --units, and that the calibration is this sensor's"


def require_readings_unit(calibration: Calibration, calibrated: np.ndarray, units: str) -> None:
    """InputError (``misread_unit``'s reason) when the readings, calibrated, show they are not in ``units``."""
    reason = misread_unit(calibration, calibrated, units)
    if reason is not None:
        raise InputError(reason)


def _shell_seen_over_an_arc(relative: np.ndarray, radius: float) -> bool:
    distance = np.linalg.norm(relative, axis=1)
    misfit = 1.4826 * float(np.median(np.abs(distance - radius)))
    thickness = math.sqrt(max(float(np.linalg.eigvalsh(np.cov(relative.T))[0]), 0.0))
    shell = misfit / radius
    directions = relative / np.maximum(distance, 1e-300)[:, None]
    mean_direction = float(np.linalg.norm(np.mean(directions, axis=0)))
    spread = float(np.linalg.eigvalsh(directions.T @ directions / len(directions))[0])
    return (shell <= MAX_SHELL_SPREAD and thickness >= MIN_THICKNESS_OVER_MISFIT * misfit
            and mean_direction <= MAX_MEAN_DIRECTION and spread >= MIN_DIRECTION_SPREAD)


__all__ = ["FAR_OUTSIDE_EARTH_UT", "UNIT_MISFIT_RATIO", "fitted_sphere", "misread_unit", "require_readings_unit"]
