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
over ``k`` circles, heading error ~ s / H. The noise's share counts what several circles share (the removed gyro
bias's error; with the steady-rate fit, each direction's own rotation axis); the spread is taken across every
circle, both directions together, so that a change at the switch of direction shows (``between_circles``)."""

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


def _turning(w: np.ndarray | None, frame: np.ndarray, bias: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray | None]:
    """The samples turning faster than GYRO_FRAME_MIN_RATE_RAD_S about the level frame's vertical (standing and
    straight samples pile up at one heading; every sample without a usable gyro), and the bias-free rates in the
    level frame (None without a gyro)."""
    if w is None or not np.isfinite(w).all():
        return np.ones(n, dtype=bool), None
    wl = (w - bias) @ frame.T
    return np.abs(wl[:, 2]) > GYRO_FRAME_MIN_RATE_RAD_S, wl


def _piece_tilt(wl: np.ndarray | None, sel: np.ndarray) -> tuple[np.ndarray, float, float]:
    """A piece's mean tilt about the level frame (rad, x and y) from the gyro, weighted as the frame's own axis is
    (``estimators.gravity.rotation_axis``): the rates across the vertical summed with the turn's sign over the yaw
    turned, ``sum(w_h s) / sum(|w_z|)``. Roll and pitch rates add only the piece's net change of roll over the
    angle it turned; the mean of w_h / w_z sample by sample, tried before, divides them by the low yaw rate of the
    ramp into a circle (0.2-0.3 uT left on those circles of a simulated drive). The readings' own plane, tried
    too, reads a change of the vertical field over the piece as tilt (the car recording's half circles: 35 % of H).
    Also its variance per axis from the gyro's noise (consecutive samples' differences: roll and pitch are smooth
    at the sample rate), n sigma^2 / sum(|w_z|)^2; and ``sum(s) / sum(|w_z|)``, what an error db of the removed gyro
    bias moves it by per rad/s (``-db sum(s) / sum(|w_z|)``: the same for every piece turned the same way at the
    same rate, the other way for the other direction). No gyro: zeros."""
    if wl is None:
        return np.zeros(2), 0.0, 0.0
    r = wl[sel, 2]
    total = max(float(np.abs(r).sum()), 1e-300)
    idx = np.flatnonzero(sel)
    nxt = idx[:-1][np.diff(idx) == 1]
    var = float(np.mean((wl[nxt + 1, :2] - wl[nxt, :2]) ** 2)) / 2.0 if nxt.size else 0.0
    return ((wl[sel, :2] * np.sign(r)[:, None]).sum(axis=0) / total, len(r) * var / total ** 2,
            float(np.sign(r).sum()) / total)


#: the centres' spread counts as the car's field changing only when the noise alone gives a larger one this rarely
#: (a one-sided chi-square test of the spread against the pieces' own noise): the spread less the noise, clipped at
#: zero, is otherwise the noise's own upper half (a simulated drive without a change: as large as the fit's own
#: covariance, counted twice)
BETWEEN_CIRCLES_LEVEL = 0.05


def _chi2_upper(dof: float, z: float = 1.6449) -> float:
    """The chi-square quantile with ``dof`` degrees of freedom that ``BETWEEN_CIRCLES_LEVEL`` (z: its normal quantile)
    leaves above it, by Wilson and Hilferty's cube-root approximation (within 1 % from 2 degrees of freedom)."""
    a = 2.0 / (9.0 * dof)
    return float(dof * (1.0 - a + z * math.sqrt(a)) ** 3)


def _noise_spread(noise: np.ndarray, shared: np.ndarray, groups: np.ndarray) -> tuple[float, float]:
    """What the noise alone gives the centres' covariance about their groups' means (``between_circles``): (its
    expected value on the diagonal, per coordinate, and the degrees of freedom of the scaled chi-square, both
    coordinates, its sum of squares follows: Satterthwaite's match of the first two moments). The pieces' own noise
    ``noise`` (variance per coordinate) and ``shared`` (k x k, per coordinate: errors common to several pieces,
    ``_pieces``). One group, equal noise, nothing shared: ``mean(noise)`` and ``2 (k - 1)``, the plain test."""
    k = len(noise)
    P = np.eye(k)
    for g in np.unique(groups):
        m_g = (groups == g).astype(float)
        P -= np.outer(m_g, m_g) / m_g.sum()
    PS = P @ (np.diag(noise) + shared)
    m = float(np.trace(PS))
    return m / (k - np.unique(groups).size), 2.0 * m * m / max(float(np.sum(PS * PS.T)), 1e-300)


def _pieces(turn: Prepared, grav: TurnGravity, centre_h: np.ndarray, Wn: np.ndarray, steady: bool = False):
    """The turn's pieces for ``between_circles``: (level-frame readings of the finite rows, those rows, the
    period, one mask a piece over those readings, each piece's centre move by its tilt over ``z_raw`` (``w_z A^-1``
    times ``_piece_tilt``) with its variance per axis over ``z_raw^2``, each piece's direction of turning (+-1, 0
    without a gyro), and the pieces' shared errors over ``z_raw^2`` (k x k, per coordinate)). Full circles of
    turning samples; with fewer than two, half circles; empty lists with fewer than two of those.

    Shared: the removed gyro bias's error db moves each piece's tilt by ``-db sum(s) / sum(|w_z|)``, alike for the
    pieces turned one way and the other way for the other direction. ``steady`` (a turn fitted on its steady-rate
    samples, each direction's readings moved by its own rotation axis, ``turn_roll``): no piece tilt (the pieces'
    tilts beyond their direction's axis are what the roll rate on the ramp into a circle and the gyro's noise give,
    ``sum(w_h s) / sum(|w_z|)`` being the net change of roll over the angle turned, not the attitude: 0.02-0.09 uT
    a piece on simulated drives, 2-5x a circle's own noise), and the error of each direction's own axis, the gyro's
    noise over its samples, shared by its pieces; the bias's error is then in that axis."""
    frame = grav.frame
    u = turn.mag @ frame.T
    ok = np.isfinite(u).all(axis=1)
    u = u[ok]
    gyro = turn.recording.gyro_rad_s
    bias = np.asarray(grav.info.get("gyro_bias_removed_rad_s", np.zeros(3)), dtype=np.float64)
    turning, wl = _turning(None if gyro is None else gyro[ok], frame, bias, len(u))
    to_shift = float(Wn[2, 2]) * np.linalg.inv(Wn[:2, :2])   # times z_raw: the centre's move per rad of tilt
    h = np.unwrap(np.arctan2(u[:, 1] - centre_h[1], u[:, 0] - centre_h[0]))
    masks: list[np.ndarray] = []
    period = 2.0 * math.pi
    for period in (2.0 * math.pi, math.pi):   # full circles; with fewer than two, half circles of known shape
        lap = _laps(h, period)
        masks = []
        for k in range(int(lap.max()) + 1):
            sel = (lap == k) & turning
            if sel.sum() >= MIN_CIRCLE_SAMPLES and float(np.ptp(h[sel])) >= period * 0.95:
                masks.append(sel)
        if len(masks) >= 2:
            break
    masks = masks if len(masks) >= 2 else []
    tilts = [_piece_tilt(wl, m) for m in masks]
    scale = float(np.sum(to_shift ** 2)) / 2.0
    kappa = np.array([t[2] for t in tilts])
    dirs = np.sign(kappa).astype(int)
    shared = float(grav.info.get("gyro_bias_var_rad2_s2", 0.0)) * scale * np.outer(kappa, kappa)
    if steady and wl is not None:
        for d in set(dirs.tolist()) - {0}:
            var_d = _piece_tilt(wl, turning & (np.sign(wl[:, 2]) == d))[1]
            shared = shared + var_d * scale * np.outer(dirs == d, dirs == d)
        tilts = [(np.zeros(2), 0.0, 0.0) for _ in tilts]
    return u, ok, period, masks, [(to_shift @ t, v * scale) for t, v, _ in tilts], dirs, shared


def tilt_shifts(turn: Prepared, grav: TurnGravity, centre_h: np.ndarray, z_raw: float, Wn: np.ndarray,
                steady: bool = False) -> np.ndarray:
    """Each reading's horizontal move (raw units, level frame) by the tilt of the piece of the turn it is in
    (``between_circles``), zero outside the pieces: circles both ways roll the car both ways, which the fit averages
    out but a residual-based covariance would count as noise. ``steady``: zero (``_pieces``)."""
    u, ok, _, masks, moves, _, _ = _pieces(turn, grav, centre_h, Wn, steady)
    moved = np.zeros((len(u), 2))
    for sel, (m, _) in zip(masks, moves):
        moved[sel] = z_raw * m
    out = np.zeros((len(ok), 2))
    out[ok] = moved
    return out


#: without an accelerometer, a full circle whose headings leave a gap wider than this (rad) takes its centre from the
#: whole turn's ellipse, as a half circle does (with one, unchanged: bench_vehicle's drives move by 0.001-0.06 deg): a circle fitted to an elliptical arc with a gap (samples left out where a vehicle without
#: accelerometer banked, ``turn_checks.level_part``) moves its centre by the soft iron, not by a change of the field
#: (simulated brief banks: 0.3-0.5 uT of 23, a 0.6-deg term against 0.01 deg realised)
PIECE_MAX_GAP_RAD = math.radians(20.0)


def _largest_gap(xy: np.ndarray, centre: np.ndarray) -> float:
    """The widest gap (rad) between the headings of ``xy`` about ``centre``, the wrap included."""
    a = np.sort(np.arctan2(xy[:, 1] - centre[1], xy[:, 0] - centre[0]))
    return float(np.max(np.diff(np.concatenate([a, a[:1] + 2.0 * math.pi])))) if a.size else 2.0 * math.pi


def between_circles(turn: Prepared, grav: TurnGravity, centre_h: np.ndarray, z_raw: float,
                    Wn: np.ndarray, steady: bool = False) -> dict[str, Any] | None:
    """The spread of the horizontal centre fitted to each full circle of the turn apart (raw units, level frame), less
    the noise's share; with fewer than two full circles the same of each half circle, the whole turn's ellipse (the
    horizontal block ``A`` of the level-frame ``Wn``) fixing its shape and radius; None with fewer than two. ``cov``:
    s^2 (1 + 1/k) (module docstring).

    Each piece's centre is taken less what the piece's own tilt ``phi`` (``_piece_tilt``) moved it by: a circle's
    body roll, which circles both ways average out of the fit and which is no change of the car's field. The
    calibrated field of a piece tilted by ``phi`` has its centre at ``sin(I) n``, so the raw centre moves by
    ``sin(I) A^-1 phi = z_raw w_z A^-1 phi`` (``A``, ``w_z``: the level-frame W's horizontal block and vertical
    scale, ``z_raw = sin(I) / w_z``).

    ``steady`` (``turn_roll``: each direction's readings moved into the common frame by its own measured rotation
    axis): the move of a direction is Z times its axis's error (the gyro's noise, the removed bias's error: opposite
    ways for the two directions), the same for all its circles; the noise floor counts it (``_noise_spread``). The
    spread is taken across every circle, both directions together: taken within a direction (each less its
    direction's mean) it was blind to a change of the car's field at the switch of direction (a door or fan at the
    stop between the right and the left circles: 1.5 uT, realised 1.44-1.53 deg for a predicted 0.63-0.70). Across
    the directions the axes' errors, larger than their stated noise on simulated drives, still over-state the term
    on drives without a change (1.65-3.0x the realised level error, tests/vehicle/test_vehicle_measured_terms.py):
    the safe side, stated."""
    u, _, period, masks, moves, _, shared = _pieces(turn, grav, centre_h, Wn, steady)
    if not masks:
        return None
    shape = Wn[:2, :2]
    inv = np.linalg.inv(shape)
    centres: list[np.ndarray] = []
    noise: list[float] = []
    for sel, (move, move_var) in zip(masks, moves):
        if period > 4.0 and (turn.has_gravity or _largest_gap(u[sel, :2], centre_h) <= PIECE_MAX_GAP_RAD):
            c, var = _centre_and_var(u[sel, :2])
        else:   # the whole turn's ellipse (shape and radius) for a half circle's centre, or a gapped circle's
            vv = (u[sel, :2] - centre_h) @ shape.T
            d, var_n = _centre_and_var(vv, float(np.median(np.linalg.norm((u[:, :2] - centre_h) @ shape.T, axis=1))))
            c, var = centre_h + inv @ d, var_n * float(np.trace(inv @ inv.T)) / 2.0
        centres.append(c - z_raw * move)
        noise.append(var + z_raw ** 2 * move_var)
    k = len(centres)
    groups = np.zeros(k, dtype=int)   # one group: a change at the switch of direction shows (docstring)
    X = np.array(centres)
    for g in np.unique(groups):
        X[groups == g] -= X[groups == g].mean(axis=0)
    dof_c = k - np.unique(groups).size
    C = X.T @ X / dof_c
    floor, dof = _noise_spread(np.array(noise), z_raw ** 2 * shared, groups)
    if float(np.trace(C)) * dof_c < _chi2_upper(dof) * floor * dof_c * 2.0 / dof:
        C = np.zeros((2, 2))     # no more spread than the noise gives (BETWEEN_CIRCLES_LEVEL): no change seen
    else:
        C = C - np.eye(2) * floor
    w, V = np.linalg.eigh(C)
    w = np.clip(w, 0.0, None)
    cov = (V * w) @ V.T * (1.0 + 1.0 / k)
    radius = float(np.median(np.linalg.norm(u[:, :2] - centre_h, axis=1)))
    return {"circles": k, "pieces": "full circles" if period > 4.0 else "half circles (one circle or less)",
            "cov": cov, "centres": np.array(centres), "spread": float(math.sqrt(w.sum())),
            "spread_rel_h": float(math.sqrt(w.sum()) / max(radius, 1e-300))}


__all__ = ["MIN_TILT_SAMPLES", "MIN_CIRCLE_SAMPLES", "PIECE_MAX_GAP_RAD", "unaveraged_tilt", "tilt_shifts", "between_circles"]
