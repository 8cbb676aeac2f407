"""Turn-only's terms measured from the turn beyond the fit's covariance (issue 20 item 2): the vehicle's tilt that
does not average out over the circles, and the car's field changing from one circle to the next.

The horizontal centre of the turn is, for full circles, the mean of the level-frame horizontal readings. A tilt
``theta_i`` of the vehicle about the level frame adds ``Z theta_i`` (Z the vertical field, raw units) to sample i's
horizontal reading, so the centre moves by ``Z mean(theta_i)``, and only by that:

* a tilt constant over the fit is the level frame's own error (the ``level_frame_*`` terms);
* a tilt that follows the heading -- a sloped lot: the slope's direction turns in the body as the field does -- adds
  a constant vector in NED, i.e. changes the circle's radius and the heading of the lot itself, not its centre;
* the rest (bumps, body roll, the accelerometer's own accelerations) moves the centre by Z times the standard error
  of its mean over the fit, which its correlation in time sets (``block_se``).

So the term is Z times that standard error, from the quasi-static samples' tilt about the level frame with its mean,
its heading-following part and (with a gyro) its part proportional to the yaw rate (centripetal acceleration, which
the accelerometer feels and the vehicle does not; body roll follows it too and is in the gyro's rotation axis, the
frame) removed. Counting the whole spread as a fixed shift (Z sigma) over-predicted a simulated drive 12-20x.

The car's own field changing between circles (a door, a fan, the engine's current) is what the recording shows and
the model cannot fit: the centre fitted to each full circle apart, their spread ``s`` (less what the noise gives a
single circle's centre) is the change a later drive sees against the mean the fit took: variance ``s^2 (1 + 1/k)``
over ``k`` circles, heading error ~ s / H."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..estimators.gravity import GYRO_FRAME_MIN_RATE_RAD_S, Prepared, TurnGravity, block_se
from ..geometry.solvers import circle_fit

#: fewest quasi-static samples the tilt's standard error is taken from (fewer: the whole spread over sqrt(n))
MIN_TILT_SAMPLES = 40
#: fewest samples in one full circle for its own centre
MIN_CIRCLE_SAMPLES = 30


def unaveraged_tilt(turn: Prepared, grav: TurnGravity, centre_h: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    """The 1-sigma (rad, about the level frame's x and y) of the vehicle's mean tilt over the turn that moves the
    fitted centre (module docstring), and what it was taken from."""
    frame = grav.frame
    rows = turn.gravity_rows()
    down = turn.down_rows[rows]
    tilt = np.column_stack([down @ frame[0], down @ frame[1]])
    u = turn.mag[rows] @ frame.T
    h = np.arctan2(u[:, 1] - centre_h[1], u[:, 0] - centre_h[0])
    cols = [np.ones(len(h)), np.cos(h), np.sin(h)]
    gyro = turn.recording.gyro_rad_s
    if gyro is not None and np.isfinite(gyro[rows]).all():
        cols.append(gyro[rows] @ frame[2])
    X = np.column_stack(cols)
    info: dict[str, Any] = {"samples": int(rows.sum()), "spread_deg": float(np.degrees(np.sqrt(np.mean(
        np.sum((tilt - tilt.mean(axis=0)) ** 2, axis=1) / 2.0)))) if rows.any() else None}
    if rows.sum() < max(MIN_TILT_SAMPLES, 2 * X.shape[1]):
        sd = np.full(2, grav.sigma_rad / math.sqrt(max(rows.sum(), 1)))
        info["how"] = "too few quasi-static samples: the per-sample spread over sqrt(n)"
        return sd, info
    coef, *_ = np.linalg.lstsq(X, tilt, rcond=None)
    resid = tilt - X @ coef
    sd = np.array([block_se(resid[:, k])[0] for k in range(2)])
    info.update(how="standard error of the residual tilt (mean, heading-following part"
                + (", yaw-rate part" if X.shape[1] > 3 else "") + " removed)",
                heading_following_deg=float(np.degrees(np.hypot(*coef[1]) + np.hypot(*coef[2])) / 2.0),
                residual_spread_deg=float(np.degrees(np.sqrt(np.mean(resid ** 2)))))
    return sd, info


def _laps(h: np.ndarray, period: float = 2.0 * math.pi) -> np.ndarray:
    """Circle number of each sample: a new circle starts once the heading is 360 deg from where the last one
    started, either way round (circles to the right, then to the left). Each circle's first sample is searched for
    in windows that double from its start, so the cost stays linear in the samples."""
    n = len(h)
    starts: list[int] = []
    j = 0
    while j < n:
        width, nxt = 64, -1
        while nxt < 0:
            hit = np.flatnonzero(np.abs(h[j:j + width] - h[j]) >= period)
            if hit.size:
                nxt = j + int(hit[0])
            elif j + width >= n:
                break
            width *= 2
        if nxt < 0:
            break
        starts.append(nxt)
        j = nxt
    return np.searchsorted(np.asarray(starts, dtype=int), np.arange(n), side="right")


def _centre_and_var(xy: np.ndarray, radius: float | None = None) -> tuple[np.ndarray, float]:
    """Centre of a circle (``radius`` given: of an arc of that radius) by ``geometry.solvers.circle_fit``, and the
    variance of each centre coordinate from its residual (mean of the two)."""
    c, _, cov = circle_fit(xy, radius=radius)
    return c, float(cov[0, 0] + cov[1, 1]) / 2.0


def _turning_tilt(w: np.ndarray | None, frame: np.ndarray, bias: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each sample's tilt about the level frame (rad, x and y) from the gyro: the rotation axis w / rate of the
    samples turning faster than GYRO_FRAME_MIN_RATE_RAD_S (body roll in the turn tilts it as it tilts the field),
    and which samples those are; no gyro: zeros, every sample."""
    n = 0 if w is None else len(w)
    if w is None or not np.isfinite(w).all():
        return np.zeros((n, 2)), np.ones(n, dtype=bool)
    w = w - bias
    rate = w @ frame[2]
    turning = np.abs(rate) > GYRO_FRAME_MIN_RATE_RAD_S
    tilt = (w @ frame[:2].T) / np.where(turning, rate, 1.0)[:, None]
    return np.where(turning[:, None], tilt, 0.0), turning


def between_circles(turn: Prepared, grav: TurnGravity, centre_h: np.ndarray, z_raw: float,
                    shape: np.ndarray) -> dict[str, Any] | None:
    """The spread of the horizontal centre fitted to each full circle of the turn apart (raw units, level frame),
    each from its turning samples less ``z_raw`` times their mean tilt (``_turning_tilt``: a circle's body roll moves its centre, and circles both
    ways average it out of the fit), less the noise's share; with fewer than two full circles the same of each half circle, the whole turn's
    ellipse (``shape``: the level-frame horizontal W block) fixing its shape and radius; None with fewer than two. ``cov``:
    s^2 (1 + 1/k) (module docstring)."""
    frame = grav.frame
    u = turn.mag @ frame.T
    ok = np.isfinite(u).all(axis=1)
    u = u[ok]
    gyro = turn.recording.gyro_rad_s
    w = None if gyro is None else gyro[ok]
    bias = np.asarray(grav.info.get("gyro_bias_removed_rad_s", np.zeros(3)), dtype=np.float64)
    tilt, turning = _turning_tilt(w, frame, bias)
    if w is None:
        tilt, turning = np.zeros((len(u), 2)), np.ones(len(u), dtype=bool)
    h = np.unwrap(np.arctan2(u[:, 1] - centre_h[1], u[:, 0] - centre_h[0]))
    centres: list[np.ndarray] = []
    noise: list[float] = []
    period = 2.0 * math.pi
    for period in (2.0 * math.pi, math.pi):   # full circles; with fewer than two, half circles of known shape
        lap = _laps(h, period)
        centres.clear()
        noise.clear()
        for k in range(int(lap.max()) + 1):
            sel = (lap == k) & turning
            span = float(np.ptp(h[sel])) if sel.any() else 0.0
            if sel.sum() < MIN_CIRCLE_SAMPLES or span < period * 0.95:
                continue
            if period > 4.0:
                c, var = _centre_and_var(u[sel, :2])
            else:   # the whole turn's ellipse (shape and radius) for the half's centre
                vv = (u[sel, :2] - centre_h) @ shape.T
                d, var_n = _centre_and_var(vv, float(np.median(np.linalg.norm((u[:, :2] - centre_h) @ shape.T, axis=1))))
                inv = np.linalg.inv(shape)
                c, var = centre_h + inv @ d, var_n * float(np.trace(inv @ inv.T)) / 2.0
            centres.append(c - z_raw * tilt[sel].mean(axis=0))
            noise.append(var)
        if len(centres) >= 2:
            break
    if len(centres) < 2:
        return None
    C = np.cov(np.array(centres).T, ddof=1) - np.eye(2) * float(np.mean(noise))
    w, V = np.linalg.eigh(C)
    w = np.clip(w, 0.0, None)
    k = len(centres)
    cov = (V * w) @ V.T * (1.0 + 1.0 / k)
    radius = float(np.median(np.linalg.norm(u[:, :2] - centre_h, axis=1)))
    return {"circles": k, "pieces": "full circles" if period > 4.0 else "half circles (one circle or less)",
            "cov": cov, "centres": np.array(centres), "spread": float(math.sqrt(w.sum())),
            "spread_rel_h": float(math.sqrt(w.sum()) / max(radius, 1e-300))}


__all__ = ["MIN_TILT_SAMPLES", "MIN_CIRCLE_SAMPLES", "unaveraged_tilt", "between_circles"]
