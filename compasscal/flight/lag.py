"""The magnetometer's lag behind the logged attitude, and what an unexported lag costs in heading.

Two estimates, each blind where the other sees:

* the residual search: the lag minimising the residual of a lag-free fit with the expected field taken to first
  order, b(t) - lag db/dt. On real logs (smooth EKF attitudes) it found 7-98 ms. With white noise on the logged
  attitude (simulated flights, 0.3 deg) db/dt from the slerped attitude is noise-dominated and the estimate shrinks
  to 0 (it returned 0 ms on every simulated flight, true 4-47 ms, issue 20);
* the derivative match (``estimators.timing.derivative_squares``): the smoothed time derivatives of the calibrated and
  the expected field, blind to constant errors (mounting rotation, offsets) and the yaw's slow wander; on simulated
  flights 0-48 ms for true 4-47 ms. The calibration is refitted at the lag found and the match repeated until the
  lag settles (``LAG_REFITS``): a lag-free calibration absorbs part of the lag (agile flights, true 40 ms: 32-36 ms,
  3-6 standard errors low; refitted, seeds 0-15 within -0.03 +- 0.87 SE of the truth).

The one whose exact expected field (slerped at t - lag) leaves the smaller residual, once the slerp's averaging of
the logged attitude's white noise is added back (``_least_residual``), is used.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core.arrays import median
from ..estimators.timing import SmoothedReference, derivative_squares, grid_minimum, white_noise_variance
from ..geometry.slerp import rotate
from .lag_firmware import ARDUPILOT_EKF_MAG_DELAY_MS, firmware_mag_delay_s
from .linear import (least_squares_rms, least_squares_rms_along, least_squares_rms_along_leaving_out, moments,
                     restriction, solve_moments, theta_matrix)
from .samples import FlightSamples
from .uncertainty import JACKKNIFE_BLOCKS

LAG_GRID_S = np.arange(-0.20, 0.2001, 0.005)
#: a lag is resolved when it lowers its cost by at least this share (a flight without turns leaves it flat;
#: simulated 10-min flights, seeds 0-19: 0.3-4.9 % for the derivative match once its interpolation noise is
#: corrected (estimators.timing._interpolation_noise; 1.8-5.9 % before, partly that artefact); the true lags of
#: the two below it are 4 and 6 ms)
LAG_MIN_GAIN = 0.002
LAG_MAX_POINTS = 50000         # the residual search uses at most this many samples, evenly spread
#: a lag is resolvable only where the magnetometer is sampled faster than this (s): at 1 Hz (PX4 logs often log
#: sensor_mag so) a lag of tens of ms is far below what the samples resolve
MAX_SAMPLE_INTERVAL_S = 0.5
#: the lag's interval is its estimate +- this many jackknife standard errors (about 95 %)
LAG_INTERVAL_SE = 2.0
#: a lag whose interval includes 0 and spans more than this (s) is not determined: PX4's export keeps the
#: firmware's EKF2_MAG_DELAY (set on simulated flights and the tuning logs, see tests/flight/test_lag_uncertainty.py)
LAG_MAX_SPAN_S = 0.05
#: the derivative match refits the calibration at the lag it found and matches again, at most this many times: a
#: lag-free calibration absorbs part of the lag (agile simulated flights, true 40 ms: 32-36 ms against it, 40.9 ms
#: against the truth-calibrated field; issue 20)
LAG_REFITS = 3
#: ... until the lag moves by less than this (s)
LAG_REFIT_TOL_S = 0.0005
#: the refits search this many grid steps either side of the lag found (+-50 ms; the refits moved it by 0.5-8 ms)
LAG_REFIT_HALF_WIDTH = 10


def spread_rows(n: int, at_most: int) -> np.ndarray:
    """At most ``at_most`` of n row indices, evenly spread (increasing: the repeats of the rounded spacing dropped,
    as np.unique drops them, without its sort)."""
    rows = np.linspace(0, n - 1, min(n, at_most)).astype(np.int64)
    return rows[np.r_[True, rows[1:] != rows[:-1]]] if rows.size else rows


def _refine(costs: np.ndarray) -> tuple[float, float, int]:
    """(lag at the minimum with parabolic refinement, gain over lag 0, index)."""
    return grid_minimum(LAG_GRID_S, costs)


def _time_blocks(t: np.ndarray, t_range: tuple[float, float]) -> np.ndarray:
    """The jackknife's block (0..JACKKNIFE_BLOCKS-1) of each time: equal spans of the flight, contiguous in time."""
    span = max(t_range[1] - t_range[0], 1e-9)
    return np.clip(((t - t_range[0]) / span * JACKKNIFE_BLOCKS).astype(np.int64), 0, JACKKNIFE_BLOCKS - 1)


def residual_lag(samples: FlightSamples, phi: np.ndarray, b0: np.ndarray, w: np.ndarray,
                 structure: str) -> tuple[float, float, int, np.ndarray, np.ndarray]:
    """The residual search (first order in the lag): (lag, gain, grid index, its cost per grid point with each
    jackknife block left out in turn (JACKKNIFE_BLOCKS, grid), the grid)."""
    rows = spread_rows(b0.shape[0], LAG_MAX_POINTS)
    h = 0.005
    bdot = (samples.expected_body(-h, rows) - samples.expected_body(h, rows)) / (2 * h)
    lag, gain, i = _refine(least_squares_rms_along(phi[rows], b0[rows], bdot, w[rows], structure, -LAG_GRID_S))
    blocks = _time_blocks(samples.t_s[rows], (samples.t_s[0], samples.t_s[-1]))
    left_out = least_squares_rms_along_leaving_out(phi[rows], b0[rows], bdot, w[rows], structure, -LAG_GRID_S,
                                                   blocks, JACKKNIFE_BLOCKS)
    return lag, gain, i, left_out[np.bincount(blocks, minlength=JACKKNIFE_BLOCKS) > 0], LAG_GRID_S


def _field_at_knots(samples: FlightSamples, b0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """(the logged attitude's times within the flight, the expected body field at them); None below 20 of them.
    The attitude at its own time stamps is the logged attitude (AttitudeSlerp.quaternions gives the stored
    quaternions there, to the bit): no slerp of the whole log (issue 23). ``b0``: the expected body field of every
    sample at lag 0, which this is, to the bit, where the magnetometer is logged with the attitude (a flight CSV:
    the same time stamps; the model field interpolated at its own times is itself)."""
    att = samples.attitude
    knots = np.flatnonzero((att.times >= samples.t_s[0]) & (att.times <= samples.t_s[-1]))
    if knots.size < 20:
        return None
    t_att = att.times[knots]
    if b0 is not None and b0.shape[0] == t_att.size and np.array_equal(t_att, samples.t_s):
        return t_att, b0
    f_att = np.column_stack([np.interp(t_att, samples.t_s, samples.field_ned[:, j]) for j in range(3)])
    return t_att, rotate(att.quat[knots], f_att, inverse=True)


def _interpolated_share(samples: FlightSamples, lag_s: float, rows: np.ndarray) -> np.ndarray:
    """2 f (1 - f) for each of ``rows``, f the fraction of t - lag between the two logged attitudes about it: the
    share of the attitude's white noise variance the slerp between them removes from the expected field."""
    times = samples.attitude.times
    q = np.clip(samples.t_s[rows] - lag_s, times[0], times[-1])
    j = np.clip(np.searchsorted(times, q, side="right") - 1, 0, times.size - 2)
    f = np.clip((q - times[j]) / (times[j + 1] - times[j]), 0.0, 1.0)
    return 2.0 * f * (1.0 - f)


def _calibrated(phi: np.ndarray, b: np.ndarray, w: np.ndarray, structure: str,
                rows: np.ndarray | slice = slice(None)) -> np.ndarray:
    """Every sample calibrated by the least-squares fit of ``structure`` on ``rows`` against ``b`` (the expected
    field at those rows)."""
    G, H, _, _ = moments(phi[rows], b, w[rows], np.zeros(b.shape[0], dtype=np.int64), 1)
    T, t0 = restriction(structure, phi.shape[1])
    return phi @ theta_matrix(solve_moments(G[0], H[0], T, t0), T, t0, phi.shape[1])


def _match(samples: FlightSamples, calibrated: np.ndarray, at_knots: tuple[np.ndarray, np.ndarray],
           grid: np.ndarray, smoothed: SmoothedReference | None = None) -> tuple[float, float, int, np.ndarray] | None:
    """One derivative match over ``grid``: (lag, gain, index in ``grid``, the cost per lag with each jackknife
    block left out in turn); None where too few instants remain. ``smoothed``: ``at_knots``' smoothed field, shared
    by the refits' matches."""
    # at the instants of the whole grid's search whatever part of it is searched (the 20,000 instants of a long
    # flight are one in several, and which ones depends on the margin the largest lag needs)
    found = derivative_squares(samples.t_s, calibrated, *at_knots, grid, span_s=float(np.max(np.abs(LAG_GRID_S))),
                               smoothed=smoothed)
    if found is None:
        return None
    at, squares = found
    costs = np.array([float(np.mean(per_lag)) for per_lag in squares])   # the derivative match's cost per lag
    lag, gain, i = grid_minimum(grid, costs)
    blocks = _time_blocks(at, (samples.t_s[0], samples.t_s[-1]))
    count = np.bincount(blocks, minlength=JACKKNIFE_BLOCKS).astype(np.float64)
    per_block = np.stack([np.bincount(blocks, weights=row, minlength=JACKKNIFE_BLOCKS) for row in squares], axis=1)
    used = count > 0
    left_out = (per_block.sum(0) - per_block[used]) / (count.sum() - count[used])[:, None]
    return lag, gain, i, left_out


def matched_lag(samples: FlightSamples, phi: np.ndarray, b0: np.ndarray, w: np.ndarray, structure: str,
                at_knots: tuple[np.ndarray, np.ndarray] | None = None
                ) -> tuple[float, float, int, np.ndarray, np.ndarray]:
    """The derivative match against the field calibrated by a fit of ``structure`` at the lag found, iterated to
    its fixed point (``LAG_REFITS``): (lag, gain, index in LAG_GRID_S, the cost per lag with each jackknife block
    left out in turn, and the lags those costs are at, of the last match). The gain is the first match's (against
    the lag-free fit, over the whole grid), which LAG_MIN_GAIN was set on; an unresolved first match is returned
    as it is, and so is one the flight does not determine (``lag_determined``). The refits search
    LAG_REFIT_HALF_WIDTH grid steps either side of the lag found, the whole grid again where a minimum (the
    flight's or a left-out block's) falls on that window's edge. ``at_knots``: ``_field_at_knots`` when already
    computed."""
    none = (0.0, 0.0, 0, np.empty((0, LAG_GRID_S.size)), LAG_GRID_S)
    at_knots = _field_at_knots(samples) if at_knots is None else at_knots
    if at_knots is None:
        return none
    # the refits on at most LAG_MAX_POINTS samples, evenly spread (a slerp at each new lag; 12 parameters)
    rows: np.ndarray | slice = slice(None)
    fitted_at, b, first_gain, lo, hi = 0.0, b0, 0.0, 0, LAG_GRID_S.size
    smoothed = SmoothedReference(*at_knots)      # the reference's smoothing and slope once for every match
    for refit in range(1 + LAG_REFITS):
        calibrated = _calibrated(phi, b, w, structure, rows)
        found = _match(samples, calibrated, at_knots, LAG_GRID_S[lo:hi], smoothed)
        if found is not None and hi - lo < LAG_GRID_S.size and _on_edge(found, hi - lo):
            lo, hi = 0, LAG_GRID_S.size
            found = _match(samples, calibrated, at_knots, LAG_GRID_S, smoothed)
        if found is None:
            return none
        lag, gain, i, left_out = found
        i, grid = i + lo, LAG_GRID_S[lo:hi]
        first_gain = gain if refit == 0 else first_gain
        if first_gain < LAG_MIN_GAIN or i in (0, LAG_GRID_S.size - 1) or abs(lag - fitted_at) <= LAG_REFIT_TOL_S:
            break
        if refit == 0 and not lag_determined({"lag_s": lag, "estimated": True,
                                              "std_s": jackknife_std_s(left_out, grid)[0]}):
            break     # a bias of a few ms is lost in its interval (the 1-hour benchmark flight: 385 ms)
        rows = spread_rows(b0.shape[0], LAG_MAX_POINTS)
        fitted_at, b = lag, samples.expected_body(lag, rows)
        lo, hi = max(0, i - LAG_REFIT_HALF_WIDTH), min(LAG_GRID_S.size, i + LAG_REFIT_HALF_WIDTH + 1)
    return lag, first_gain, i, left_out, grid


def _on_edge(found: tuple[float, float, int, np.ndarray], n: int) -> bool:
    """Whether a match's minimum, or that of one of its left-out curves, lies on the edge of its n lags."""
    return found[2] in (0, n - 1) or any(int(np.argmin(row)) in (0, n - 1) for row in found[3])


def jackknife_std_s(left_out_costs: np.ndarray, grid: np.ndarray = LAG_GRID_S) -> tuple[float, list[float]]:
    """The delete-one-block jackknife standard error of the lag (s) from its cost curves over ``grid`` with each
    time block left out (rows): sqrt((K-1)/K sum (lag_k - mean)^2), and the K lags. NaN with fewer than 3
    blocks."""
    lags = [grid_minimum(grid, row)[0] for row in left_out_costs if np.all(np.isfinite(row))]
    k = len(lags)
    if k < 3:
        return float("nan"), lags
    d = np.asarray(lags) - np.mean(lags)
    return float(np.sqrt((k - 1) / k * np.sum(d * d))), lags


def lag_interval_s(lag: dict[str, Any]) -> tuple[float, float] | None:
    """The lag's interval, estimate +- LAG_INTERVAL_SE standard errors (s); None without a standard error."""
    se = lag.get("std_s")
    if se is None or not np.isfinite(se):
        return None
    return lag["lag_s"] - LAG_INTERVAL_SE * se, lag["lag_s"] + LAG_INTERVAL_SE * se


def lag_determined(lag: dict[str, Any]) -> bool:
    """An estimated lag is determined unless its interval includes 0 and spans more than LAG_MAX_SPAN_S."""
    interval = lag_interval_s(lag)
    if not lag.get("estimated") or interval is None:
        return False
    lo, hi = interval
    return not (lo <= 0.0 <= hi and hi - lo > LAG_MAX_SPAN_S)


def _least_residual(samples: FlightSamples, phi: np.ndarray, w: np.ndarray, structure: str, found: dict[str, Any],
                    at_knots: tuple[np.ndarray, np.ndarray] | None) -> str:
    """The candidate (name: (lag, ...)) whose exact expected field (slerped at t - lag) leaves the smaller residual
    of a fit of ``structure``, with what the slerp between two noisy logged attitudes removes of their white noise
    added back (``_interpolated_share``): without it a lag halfway between two attitude samples leaves the smaller
    residual whatever the true lag (agile simulated flights, true 40 ms, attitudes every 20 ms: 0.579 uT at
    35 ms, 0.611 at 40, 0.573 at 45; the residual search's 28-33 ms was chosen over the derivative match's
    37-41 ms on 15 of 16 seeds)."""
    rows = spread_rows(phi.shape[0], LAG_MAX_POINTS)
    noise = 0.0 if at_knots is None else white_noise_variance(*at_knots)
    cost = {name: least_squares_rms(phi[rows], samples.expected_body(v[0], rows), w[rows], structure) ** 2
            + noise * float(np.average(_interpolated_share(samples, v[0], rows), weights=w[rows]))
            for name, v in found.items()}
    return min(cost, key=lambda name: cost[name])


def estimate_lag(samples: FlightSamples, phi: np.ndarray, b0: np.ndarray, w: np.ndarray,
                 structure: str) -> dict[str, Any]:
    """Magnetometer-to-attitude lag (> 0: the magnetometer is late): the resolved estimate of the two whose exact
    expected field leaves the smaller residual (``_least_residual``); 0 (``estimated`` False) when neither is
    resolved. ``std_s``: its delete-one-block jackknife standard error (``jackknife_std_s``: the chosen method's
    estimate with each tenth of the flight left out in turn), ``determined``: ``lag_determined``."""
    dt = median(np.diff(samples.t_s))      # core.arrays.median: np.median's figure, faster on 360,000
    if not dt <= MAX_SAMPLE_INTERVAL_S:
        return {"lag_s": 0.0, "estimated": False, "gain": 0.0, "why": f"magnetometer sampled every {dt:.2g} s"}
    found, edge, unresolved = {}, {}, {}
    at_knots = _field_at_knots(samples, b0)
    for name, lag, gain, i, left_out, grid in (("residual", *residual_lag(samples, phi, b0, w, structure)),
                                               ("derivative", *matched_lag(samples, phi, b0, w, structure,
                                                                           at_knots))):
        if gain < LAG_MIN_GAIN:
            if len(left_out):     # what an unresolved lag may be (fit.py: the prediction's lag term at 0)
                unresolved[name] = (lag, jackknife_std_s(left_out, grid)[0])
            continue
        # a minimum on the search's edge is no minimum: the cost still falls beyond +-0.2 s, which is not a
        # magnetometer's lag (px4_esc_status, 5 Hz, one of the benchmark's training folds: the derivative match at
        # +200 ms, its fit then 3x worse on the held-back block at lag 0 than at 7 ms)
        if i in (0, LAG_GRID_S.size - 1):
            edge[name] = lag
            continue
        found[name] = (lag, gain, left_out, grid)
    if not found:
        return {"lag_s": 0.0, "estimated": False, "gain": 0.0, **({"at_grid_edge_s": edge} if edge else {}),
                **({"unresolved_s": unresolved} if unresolved else {})}
    best = next(iter(found)) if len(found) == 1 else _least_residual(samples, phi, w, structure, found, at_knots)
    lag, gain, left_out, grid = found[best]
    std_s, lags_k = jackknife_std_s(left_out, grid)
    out = {"lag_s": lag, "estimated": True, "gain": gain, "method": best, "std_s": std_s,
           "jackknife_lags_s": lags_k, "candidates_s": {k: v[0] for k, v in found.items()},
           **({"at_grid_edge_s": edge} if edge else {})}
    out["determined"] = lag_determined(out)
    return out


def lag_summary(lag: dict[str, Any]) -> str:
    """The lag as the summary and the report state it: "46 +- 2 ms", "36 +- 33 ms, poorly determined",
    "0 ms (not resolved by the flight)", "40 ms (given)"."""
    ms = f"{lag['lag_s'] * 1e3:.0f}"
    if lag.get("given"):
        return f"{ms} ms (given)"
    if not lag.get("estimated"):
        return f"{ms} ms (not resolved by the flight)"
    if "std_s" not in lag:
        return f"{ms} ms"
    se = lag["std_s"]
    if se is None or not np.isfinite(se):
        return f"{ms} ms (no standard error: too few time blocks)"
    return f"{ms} +- {se * 1e3:.0f} ms" + ("" if lag_determined(lag) else ", poorly determined")


def undetermined_note(lag: dict[str, Any]) -> str:
    """The note on an estimated lag the flight does not determine ('' otherwise): one whose interval includes 0 and
    is wide, or one without a standard error (too few time blocks to check it), which ``lag_determined`` does not
    count as determined either, so the fit, the file and the export agree on it."""
    if not lag.get("estimated") or lag_determined(lag):
        return ""
    keep = ("so no export writes it (a PX4 export keeps the vehicle's EKF2_MAG_DELAY; ArduPilot has no lag "
            "parameter); fly faster turns to measure it")
    interval = lag_interval_s(lag)
    if interval is None:
        return (f"the magnetometer lag {lag_summary(lag)}: without a standard error the flight does not determine "
                f"it, {keep}")
    return (f"the magnetometer lag {lag_summary(lag)}: its interval (+-{LAG_INTERVAL_SE:g} jackknife standard "
            f"errors over {JACKKNIFE_BLOCKS} time blocks) {interval[0] * 1e3:.0f} to {interval[1] * 1e3:.0f} ms "
            f"includes 0 and spans more than {LAG_MAX_SPAN_S * 1e3:.0f} ms, {keep}")


def lag_costs_deg(samples: FlightSamples, lag: dict[str, Any], fitted_at_s: float) -> tuple[float, float | None]:
    """The heading error (deg, RMS) the part of the lag the firmware does not remove costs (the lag beyond the one
    fitted at, or the whole lag where it was fitted at it): at the estimate, and at the end of its interval
    farther from that (None without an interval)."""
    lag_s = float(lag["lag_s"])
    base = fitted_at_s if abs(lag_s - fitted_at_s) > 0 else 0.0
    rate = yaw_rate_rms(samples)     # once for both: the yaw rate does not depend on the lag
    at_estimate = _heading_error_deg(rate, lag_s - base) if lag_s != base else 0.0
    interval = lag_interval_s(lag)
    if interval is None:
        return at_estimate, None
    return at_estimate, _heading_error_deg(rate, max(abs(interval[0] - base), abs(interval[1] - base)))


def yaw_rate_rms(samples: FlightSamples) -> float:
    """RMS over the flight of the turn rate about the vertical (rad/s) between successive logged attitudes: the
    down component of the rotation vector of R_{i+1} R_i^-1 (NED frame) over the time step; NaN with fewer than 3
    attitudes. The quaternion algebra of scipy's ``(R[1:] * R[:-1].inv()).as_rotvec()`` on arrays (1.5 s of
    scipy's rotation products per 1-hour log at 100 Hz, issue 23, against ~30 ms)."""
    att = samples.attitude
    t = att.times
    if t.size < 3:
        return float("nan")
    # the logged attitudes at their own times (what the slerp returns there, to the bit), as contiguous rows; the
    # step q_{i+1} q_i^-1 written out as ``quaternion_product`` forms it, with only what is used: its w and z turned
    # the shorter way round (as as_rotvec takes it) and the norm of its vector part, which the turn leaves as it is
    # (the same figures to the bit as the product, its sign flip and np.linalg.norm; issue 23)
    qT = np.ascontiguousarray(att.quat.T)
    pw, px, py, pz = qT[:, 1:]
    cw, cx, cy, cz = qT[0, :-1], -qT[1, :-1], -qT[2, :-1], -qT[3, :-1]
    w = pw * cw - px * cx - py * cy - pz * cz
    x = pw * cx + px * cw + py * cz - pz * cy
    y = pw * cy - px * cz + py * cw + pz * cx
    z = pw * cz + px * cy - py * cx + pz * cw
    turn = np.where(w < 0, -1.0, 1.0)
    w *= turn
    z *= turn
    angle = 2.0 * np.arctan2(np.sqrt(x * x + y * y + z * z), w)
    small = angle <= 1e-3                                 # as_rotvec's series below 1e-3 rad
    a2 = angle * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(small, 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0, angle / np.sin(angle / 2.0))
    rate = scale * z / np.diff(t)
    return float(np.sqrt(np.mean(rate ** 2)))


def _heading_error_deg(yaw_rate_rms_rad_s: float, lag_s: float) -> float:
    if not np.isfinite(lag_s):
        return float("nan")
    return float(np.degrees(yaw_rate_rms_rad_s * abs(lag_s)))


def lag_heading_error_deg(samples: FlightSamples, lag_s: float) -> float:
    """Heading error (deg, RMS over the flight) a lag of ``lag_s`` costs where the firmware does not compensate
    it: the yaw rate about the vertical (from the logged attitude, ``yaw_rate_rms``) times the lag."""
    return _heading_error_deg(yaw_rate_rms(samples), lag_s)


__all__ = ["ARDUPILOT_EKF_MAG_DELAY_MS", "firmware_mag_delay_s", "LAG_GRID_S", "LAG_MIN_GAIN",
           "MAX_SAMPLE_INTERVAL_S", "LAG_INTERVAL_SE", "LAG_MAX_SPAN_S", "residual_lag", "matched_lag",
           "jackknife_std_s", "lag_interval_s", "lag_determined", "estimate_lag", "lag_summary",
           "undetermined_note", "lag_costs_deg", "lag_heading_error_deg", "yaw_rate_rms"]
