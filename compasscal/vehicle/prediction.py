"""A vehicle method's predicted heading error: the part the recording tells, apart from its assumed terms (issue 20).

As ``calibrate`` does (``pipeline.prediction``): the *predicted* part is what is measured on the recordings -- the
parameter covariance of the fit (noise, correlated residuals, the bench's own uncertainty) and the systematic terms
measured from the samples (turn-only's level frame and the vehicle's tilt about it, from the quasi-static samples'
spread); it is ``level`` / ``tilt30`` and the only part ``--max-heading-error`` judges (``workflow.judge``). An
*assumed* term -- an input the recordings cannot check: the field model's error at the site, a user-given site or
date, the z scale taken equal to the horizontal one, a user-given heading -- is stated under ``assumed`` with its
size, the heading it costs and how to measure it, never counted as predicted and never judged.

Each method puts its systematic terms into ``MethodResult.terms`` (the change of (offset, W) at +1 sigma, and its
kind); the method's ``covariance`` holds every term, so the predicted part is it less the assumed terms' outer
products, and the total with them is stated as ``{level,tilt30}_with_assumed``.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace
from typing import Any

import numpy as np

from ..core.errors import FieldModelError
from ..core.limits import ASSUMED_LEVEL_STD_RAD, DEFAULT_DIP_DEG
from ..flight.still import DATE_ERROR_YR
from ..geomag import decimal_year
from ..pipeline.prediction import at_worst_yaw
from ..pipeline.prediction_parts import parts_text
from ..quality import figures as quality
from .common import MethodResult, Site, wmm

#: 1-sigma (km, per horizontal axis) of a position the user gives rather than the log's GPS fix: the site given as
#: its town's coordinates, not surveyed. An assumption, stated as one (``site_terms``), with how to remove it.
SITE_ERROR_KM = 10.0
_KM_PER_DEG_LAT = 111.2

#: how each assumed input is measured instead (stated with it)
MEASURE = {
    "inclination": "measure the inclination on site: a full rotation of the mounted compass with an accelerometer "
                   "(--reference), or a bench rotation (--bench: tilt-aware takes the dip from it)",
    "declination": "measure the declination on site (sight a surveyed line with the compass, or a GNSS "
                   "dual-antenna heading against the magnetic heading)",
    "field_strength": "measure |B| on site with a calibrated magnetometer, or give --bench (its field strength)",
    "site": "give the site to better than a kilometre (--lat/--lon from a GNSS fix), or log with GPS",
    "date": "pass the recording's real date (--date), or log with GPS time",
    "z_scale": "a bench rotation (--bench, tilt-aware) measures the z scale; so does a full rotation of the mounted "
               "compass (--reference)",
    "gain": "a bench rotation (--bench, tilt-aware) measures the z scale instead of the datasheet's gain",
    "heading": "take the heading from a GNSS dual-antenna receiver or a surveyed line and state its 1-sigma "
               "(--heading-std)",
    "gyro_axis": "turn the mounted sensor about several axes (a full rotation, --reference): the field's rotation "
                 "seen by the magnetometer against the gyro's measures their alignment",
    "tilt": "set the vehicle on a surveyed level surface and compare the accelerometer's roll and pitch with 0",
    "level_frame": "log the accelerometer with the turn (accel_x, accel_y, accel_z columns): turn-only then measures "
                   "the level frame from its still samples (and a gyro's rotation axis); or log the vehicle's "
                   "attitude (roll, pitch, yaw from its INS/AHRS) and run `compasscal flight` on it",
}


def term(delta: np.ndarray, kind: str, size: float, unit: str, text: str, how: str | None = None) -> dict[str, Any]:
    """One systematic term of ``MethodResult.terms``; ``delta``: the (offset, W row-major) change at +1 sigma, 3 or
    12 values (an offset-only term)."""
    d = np.zeros(12)
    v = np.asarray(delta, dtype=np.float64).ravel()
    d[:v.size] = v
    return {"delta": d, "kind": kind, "size": float(size), "unit": unit, "term": text, "how_to_measure": how}


def site_terms(site: Site, inclination_deg: float) -> dict[str, float]:
    """The inclination's 1-sigma (deg) from a position and a date the user gave (none for what came from the log's
    GPS fix): the model's inclination gradient over SITE_ERROR_KM per horizontal axis, and its change over
    ``flight.still.DATE_ERROR_YR`` (the project's tolerance for a --date that disagrees with the log)."""
    out: dict[str, float] = {}

    def incl(s: Site) -> float | None:
        try:
            return float(wmm(s)["inclination_deg"])
        except (FieldModelError, ValueError):
            return None

    if not site.position_from_log:
        dlat = SITE_ERROR_KM / _KM_PER_DEG_LAT
        dlon = dlat / max(math.cos(math.radians(site.lat_deg)), 0.05)
        north = incl(replace(site, lat_deg=site.lat_deg + (dlat if site.lat_deg + dlat <= 90 else -dlat)))
        east = incl(replace(site, lon_deg=(site.lon_deg + dlon + 180.0) % 360.0 - 180.0))
        if north is not None and east is not None:
            out["site"] = math.hypot(north - inclination_deg, east - inclination_deg)
    if not site.date_from_log:
        year = float(decimal_year(site.date))
        later = incl(replace(site, date=year + DATE_ERROR_YR))
        later = incl(replace(site, date=year - DATE_ERROR_YR)) if later is None else later
        if later is not None:
            out["date"] = abs(later - inclination_deg)
    return out


def assumed_level_text(axis: str, sd_rad: float, info: dict[str, Any]) -> str:
    """The words of turn-only's level-frame term about ``axis`` without an accelerometer: an input, not a measurement
    (``estimators.gravity``: at least ``ASSUMED_LEVEL_STD_RAD``, widened to the readings' plane's tilt)."""
    plane = info.get("readings_plane_offset_deg")
    return (f"the level frame about its {axis} axis: no accelerometer, so the sensor's z axis is taken as the vertical, "
            f"+-{math.degrees(sd_rad):.2f} deg (at least {math.degrees(ASSUMED_LEVEL_STD_RAD):g} deg"
            + ("" if plane is None else f", or the tilt of the readings' plane from the sensor's x-y plane, "
               f"{plane:.2f} deg: soft iron or a tilted mount, which the magnetometer alone cannot tell apart") + ")")


def site_term_text(name: str, sd_deg: float) -> str:
    if name == "site":
        return (f"the site given by the user, not the log ({SITE_ERROR_KM:g} km per axis assumed: inclination "
                f"+-{sd_deg:.3f} deg)")
    return f"the date given by the user ({DATE_ERROR_YR:g} year assumed: inclination +-{sd_deg:.3f} deg)"


#: which part of the predicted figure a measured term is stated in (``{level,tilt30}_from_<part>``); the rest: the
#: level frame and the vehicle's tilt
_PART = {"between_circles": "between_circles", "heading": "given_heading", "heading_coverage": "heading_coverage",
         "soft_iron": "soft_iron"}


def _worst_deg(var: np.ndarray) -> float:
    return float(np.degrees(np.sqrt(np.max(np.clip(var, 0.0, None)))))


def vehicle_prediction(result: MethodResult) -> dict[str, Any]:
    """The quality record's ``predicted_heading_error_deg`` of a vehicle method (the fields ``calibrate`` uses where
    the meaning is the same): ``level`` / ``tilt30`` the predicted part (worst 1-sigma over yaw), of which
    ``*_from_parameters`` the fit's covariance alone and ``*_from_level_frame`` the measured frame and tilt terms, ``*_from_between_circles`` the horizontal centre's
    change from one circle to the next (``measured_terms``), ``*_from_heading_coverage`` the pull of samples piled
    at one heading (``turn_only``);
    ``assumed``: each assumed term's size and heading cost, their total, the total with them, how to measure."""
    dip = DEFAULT_DIP_DEG if result.dip_deg is None else float(result.dip_deg)
    if result.covariance is None:
        return {"level": None, "tilt30": None, "dip_deg_assumed": dip}
    terms = result.terms
    groups: dict[str, list[np.ndarray]] = {}
    for k, t in terms.items():
        if t["kind"] == "measured":
            groups.setdefault(_PART.get(re.sub(r"_(x|y|\d+)$", "", k), "level_frame"), []).append(t["delta"])
    assumed = {k: t for k, t in terms.items() if t["kind"] == "assumed"}
    cov = np.asarray(result.covariance, dtype=np.float64)
    predicted = cov - sum((np.outer(t["delta"], t["delta"]) for t in assumed.values()), np.zeros((12, 12)))
    parameters = predicted - sum((np.outer(d, d) for g in groups.values() for d in g), np.zeros((12, 12)))
    out: dict[str, Any] = {"dip_deg_assumed": dip}
    a_out: dict[str, Any] = {}
    rows = {k: {"name": k, "term": t["term"], "size": t["size"], "unit": t["unit"],
                "how_to_measure": t["how_to_measure"]} for k, t in assumed.items()}
    for key, tilt in (("level", 0.0), ("tilt30", quality.PREDICTION_TILT_DEG)):
        g = quality.heading_error_gradient(result.matrix, result.field_strength, dip, tilt)
        var = np.einsum("ni,ij,nj->n", g, predicted, g)
        # each part at the yaw the total is worst at, so that they add to it (referee L2: each its own worst over yaw
        # summed to 10.02 deg for 9.78 on vn100 level, 13.09 for 12.15 at 30 deg tilt)
        parts = {part: sum(((g @ d) ** 2 for d in deltas), np.zeros(len(g))) for part, deltas in groups.items()}
        out[key], at = at_worst_yaw(var, {"parameters": np.einsum("ni,ij,nj->n", g, parameters, g), **parts})
        out.update({f"{key}_from_{part}": value for part, value in at.items()})
        if assumed:
            each = {k: (g @ t["delta"]) ** 2 for k, t in assumed.items()}
            a_var = sum(each.values(), np.zeros(len(g)))
            a_out[key] = _worst_deg(a_var)
            a_out[f"{key}_with_assumed"] = _worst_deg(var + a_var)
            for k, v in each.items():
                rows[k][key] = _worst_deg(v)
    if assumed:
        a_out.update({"term": "what the recordings cannot tell: " + "; ".join(r["term"] for r in rows.values()),
                      "how_to_measure": "; ".join(f"{k}: {r['how_to_measure']}" for k, r in rows.items()
                                                  if r["how_to_measure"]),
                      "terms": list(rows.values())})
        out["assumed"] = a_out
    return out


def prediction_lines(pred: Any, max_heading_error_deg: float | None = None) -> list[str]:
    """What a user reads of a vehicle prediction (a mapping or the quality record): the predicted part, its parts,
    and each assumed term apart."""
    # the quality record keeps the parts it has no field for in ``extra``: read its JSON object
    record = pred if isinstance(pred, dict) else pred.to_dict()

    def get(name: str) -> Any:
        return record.get(name)

    level, tilt30 = get("level"), get("tilt30")
    if level is None:
        return []
    assumed = get("assumed") or {}
    with_assumed = ("" if assumed.get("tilt30_with_assumed") is None else
                    f" ({assumed['level_with_assumed']:.3g} and {assumed['tilt30_with_assumed']:.3g} deg with the "
                    "assumed terms below)")
    lines = [f"predicted 1-sigma heading error (from the recordings): level {level:.3g} deg, at 30 deg tilt "
             f"{tilt30:.3g} deg" + with_assumed]
    # the parts at the yaw each figure is worst at (``vehicle_prediction``): they add to it in quadrature
    at, parts, _ = parts_text(record)
    if parts:
        lines.append(f"  of which, at {at}, adding in quadrature: {parts}"
                     + ("" if max_heading_error_deg is None else
                        f"; judged against --max-heading-error {max_heading_error_deg:g} deg"))
    if assumed.get("level") is not None:
        lines.append(f"assumed, not predicted (not judged): up to {assumed['level']:.3g} deg level, "
                     f"{assumed['tilt30']:.3g} deg at 30 deg tilt; with them level "
                     f"{assumed['level_with_assumed']:.3g} deg, at 30 deg tilt {assumed['tilt30_with_assumed']:.3g} deg")
        for t in assumed.get("terms", []):
            lines.append(f"  assumed: {t['term']}: up to {t.get('level', float('nan')):.2g} deg level"
                         + (f"; to measure it: {t['how_to_measure']}" if t.get("how_to_measure") else ""))
    return lines


__all__ = ["SITE_ERROR_KM", "MEASURE", "term", "site_terms", "site_term_text", "assumed_level_text",
           "vehicle_prediction", "prediction_lines"]
