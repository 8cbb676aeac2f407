"""The body's roll in a turn (issue 20): which of the turn's samples the gyro's rotation axis is the level frame of.

A car rolls outward in a steady turn (its suspension: ~0.3-1.5 deg per m/s^2 of lateral acceleration) and pitches
when it speeds up or brakes. While it circles at a steady rate the roll is constant, the gyro's rotation axis is the
world's vertical in body axes, and the readings lie on the circle about that axis: fitted there, turn-only's offset
and W are the car's, right for the straight driving after it too (a firmware levels them with its own attitude). So
the gyro's axis is the frame; the frame of the samples at rest (the accelerometer's) is not: it differs from the
axis by the steady roll and leaks ``tan(I)`` times it into the heading (simulated drives, ``benchmarks/
bench_vehicle.py``'s level-frame table). What the rotation axis is not the frame of are the samples at another roll:
the ramp into and out of each circle (the roll grows with the rate squared at a fixed radius), standing and driving
straight. Their readings sit ``Z`` times the roll difference off the steady circle and pull the fit: one-way circles
on a simulated drive, 1.5 deg/(m/s^2) of roll, 1.3 deg of heading RMS on the town drive against 0.27 for the true
calibration. So the ellipse is fitted on the samples turning at a steady rate (``STEADY_RATE_BAND`` of each
direction's median rate). Circles both ways roll the body both ways: each direction's readings lie about its own
axis ``a_d``; they are moved into the common frame (down ``n``) by ``sin(I) W^-1 (a_d - n)`` (W in body axes,
unit field) before the fit, as the readings of a circle about ``n`` would be.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from ..estimators.gravity import GYRO_FRAME_MIN_RATE_RAD_S, GYRO_FRAME_MIN_SAMPLES, Prepared, TurnGravity

#: a sample turns at its direction's steady rate when its rate is within this share of that direction's median
#: (turning samples only): the roll goes with the rate squared on a circle of fixed radius, so the kept samples' roll
#: is within ~30 % of the steady one
STEADY_RATE_BAND = 0.15
#: the kept samples must still cover every heading: each of this many equal sectors of the circle holds some
HEADING_SECTORS = 12


def _covers_every_heading(u_h: np.ndarray) -> bool:
    c = u_h.mean(axis=0)
    sector = np.floor((np.arctan2(u_h[:, 1] - c[1], u_h[:, 0] - c[0]) + math.pi) / (2 * math.pi) * HEADING_SECTORS)
    return np.unique(np.clip(sector, 0, HEADING_SECTORS - 1)).size == HEADING_SECTORS


def steady_turn(turn: Prepared, grav: TurnGravity) -> dict[str, Any] | None:
    """The samples turning at a steady rate about the gyro's rotation axis (module docstring): ``keep`` (mask over
    the turn), ``axes`` (each direction's own rotation axis, body axes, down: (mask, axis)); None where the level
    frame is not the gyro's axis, or the steady samples are too few or miss a heading (then every sample is fitted,
    as before)."""
    w = turn.recording.gyro_rad_s
    if w is None or grav.info.get("level_frame_source") != "gyro rotation axis":
        return None
    bias = np.asarray(grav.info.get("gyro_bias_removed_rad_s", np.zeros(3)), dtype=float)
    ok = np.isfinite(w).all(axis=1) & np.isfinite(turn.mag).all(axis=1)
    wb = np.where(ok[:, None], np.nan_to_num(w) - bias, 0.0)
    rate = wb @ grav.frame[2]
    keep = np.zeros(len(rate), dtype=bool)
    axes = []
    for s in (1.0, -1.0):
        m = ok & (np.sign(rate) == s) & (np.abs(rate) > GYRO_FRAME_MIN_RATE_RAD_S)
        if m.sum() < GYRO_FRAME_MIN_SAMPLES:
            continue
        med = float(np.median(np.abs(rate[m])))
        sel = m & (np.abs(np.abs(rate) - med) <= STEADY_RATE_BAND * med)
        if sel.sum() < GYRO_FRAME_MIN_SAMPLES:
            continue
        a = (wb[sel] * s).sum(axis=0)
        axes.append((sel, a / np.linalg.norm(a)))
        keep |= sel
    if not axes or not _covers_every_heading((turn.mag[keep] @ grav.frame.T)[:, :2]):
        return None
    return {"keep": keep, "axes": axes, "dropped": int(ok.sum() - keep.sum()),
            "axis_apart_deg": [float(np.degrees(np.arccos(np.clip(a @ grav.frame[2], -1.0, 1.0)))) for _, a in axes]}


def into_common_frame(mag: np.ndarray, steady: dict[str, Any], frame: np.ndarray, W_level: np.ndarray,
                      incl_deg: float) -> np.ndarray:
    """The readings of each direction's steady samples moved from its own axis ``a_d`` into the common level
    ``frame`` (rows: x, y, down in body axes): ``m - sin(I) W^-1 (a_d - down)``, ``W_level`` the calibration matrix
    in that frame (unit field), ``incl_deg`` the inclination the fit uses."""
    out = np.array(mag, dtype=float, copy=True)
    inv = np.linalg.inv(frame.T @ W_level @ frame)
    for sel, a in steady["axes"]:
        out[sel] -= math.sin(math.radians(incl_deg)) * (inv @ (a - frame[2]))
    return out


def fitted_turn(turn: Prepared, steady: dict[str, Any], frame: np.ndarray, mag: np.ndarray,
                bias: np.ndarray) -> Prepared:
    """The turn as the model fits it, for the terms measured from the fitted samples (the centre's change between
    circles, the pieces' tilts): the kept samples, their readings ``mag`` (moved into the common frame) and their
    gyro moved alike, ``w - rate (a_d - down)`` (``rate`` about the common down, ``bias`` removed first), so that a
    piece's tilt from the gyro is what is left beyond its direction's axis and is not taken out twice."""
    w = turn.recording.gyro_rad_s
    assert w is not None    # steady_turn needs a gyro
    w = np.array(w, dtype=float, copy=True)
    for sel, a in steady["axes"]:
        w[sel] -= np.outer((w[sel] - bias) @ frame[2], a - frame[2])
    keep = steady["keep"]
    rec = replace(turn.recording.select(keep), mag=mag, gyro_rad_s=w[keep])
    return replace(turn, recording=rec, down=None if turn.down is None else turn.down[keep], static=turn.static[keep])


def describe(steady: dict[str, Any]) -> str:
    both = len(steady["axes"]) == 2
    return (f"fitted on the {int(steady['keep'].sum())} samples turning at a steady rate (within "
            f"{100 * STEADY_RATE_BAND:.0f} % of the median; {steady['dropped']} ramping, standing or straight samples "
            "at another body roll left out)" + (": each direction's readings moved from its own rotation axis ("
                                                 + " and ".join(f"{d:.2f}" for d in steady["axis_apart_deg"])
                                                 + " deg from the common one: the body's roll) into the common frame"
                                                 if both else ""))


__all__ = ["STEADY_RATE_BAND", "steady_turn", "into_common_frame", "fitted_turn", "describe"]
