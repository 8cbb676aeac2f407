"""Readings given in a unit a power of ten off, which the calibration's magnitude check cannot see (``apply``,
``heading``).

With a hard iron about the size of the field, readings taken 10x too small (uT read as mgauss) calibrate to
``W (x/10 - o)``, nearly ``-W o``: a magnitude within the ratio check's range (0.5-2 F), readings not "near zero", so
that check passes and a heading of the hard iron is written. What tells the unit is the sphere the calibrated
readings turn on, as ``calibrate`` tells it from the fitted radius: read in the right unit they lie on a sphere of
the site's field (Earth's 15-100 uT, whatever the disturbance) around the origin; read 10x too small, on a sphere a
tenth of that around ``-0.9 W o``. A sphere (free centre and radius) is fitted to the calibrated readings, and the
readings are refused only when the points are a thin shell seen over a wide cap (``_shell_seen_over_an_arc``) and
its radius lies far outside any field on Earth (below half its lowest, above twice its highest): no disturbance brings
a turning sensor there.

What decides is the shell test, not the radius's standard error: that error (``fitted_sphere``, "3 standard
errors") assumes independent readings, while a recording's successive readings are serially correlated, and the
algebraic fit is biased on a partial arc (reviewer3: broad_27 under broad_03's calibration, read in mgauss, fits
r = 5.50 +- 0.079 uT for a true 44 uT sphere). It is a guard against an undetermined fit (inf for a circle or a
point), not a valid significance test.

What it catches: readings whose directions fill a wide cap evenly, a half-angle of about 49 deg or more
(``MIN_DIRECTION_SPREAD``), as sets of static shots over many attitudes do (magcal_fixture_ab, tuning set). What it
does not: real hand-held recordings (reviewer3: the BROAD trials, uT read as mgauss with a hard iron 1-2 fields,
0 of 15 refused), whose directions fill a narrower or uneven cap; a level turn (a circle) or a sensor at rest is
never refused either. There the mistake goes unseen, as the magnitude check is all it gets. A spread of 0.04 would
catch those 15 but refused 1 of 900 simulated sensors at rest (reviewer3), so the limit is kept.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import InputError
from ..core.limits import EARTH_FIELD_UT
from ..core.units import FIELD_UNITS_UT, normalise_unit
from .calibration import Calibration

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
    """A one-line reason (naming the fix) when the calibrated readings ``calibrated`` (N, 3; read in ``units``,
    converted into the calibration's and calibrated) turn on a sphere far outside any field on Earth (module
    docstring); None when they do not, when they are not a thin shell over a wide cap (most hand-held recordings:
    the mistake is then not seen), or when the calibration is in raw counts (no size in uT)."""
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
            if size_u is not None and name != stated and 0.5 <= size_u / size / factor <= 2.0]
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


__all__ = ["FAR_OUTSIDE_EARTH_UT", "fitted_sphere", "misread_unit", "require_readings_unit"]
