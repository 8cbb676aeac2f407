"""Stretches of a recording made in another field: where the calibrated |field| departs from what the same field
directions in the sensor read at other times of the file.

A calibration's error is a function of the field's direction in the sensor (an offset, a scale, soft iron): every
visit of one direction reads the same |field| to within the noise and the direction's spread inside a coverage
cell. A stretch that reads another |field| in directions the rest of the file also visits was recorded in another
field (the sensor rested on or near steel, a magnet came close), which no calibration of the sensor describes.

The identity check's held-back misfit counts such a stretch as the input's own misfit wherever a held-back block
falls on it. Tuning set: broad_01's whole file rests at its start and end in one pose reading |field| 3.9-4.0 %
below the file's median, where the same sensor directions (within 5 deg) read 1.0 % above it while it turns (and
the rests' dip is 71.3-71.6 deg, 69 while it turns); the last block the check holds back (t 179-199 s) is that
rest, 51 % of the held-back scatter's square (3.32 %: 5.51 deg stated), where bench_real's fitting part (its first
60 %) holds back only turning blocks (1.95 %: 2.81 deg). Not the seed's chance: 100 of the 120 choices of 3 of the
10 blocks hold back some rest (median 5.4 deg), the other 20 state 2.9. Its rests, t 0-37 s and 157-199 s, depart
from the other visits of their direction by -4.5 and -5.1 % (about 7 and 8 robust sigma of every visit's
departure, 0.66 %); without them (t 37-157 s, what the refusal says to keep) auto hands out full-accel at 1.57 deg
predicted (the lag's 1.10 in it), realised 1.63 on that span's last 40 % (in-sample: the fit saw those rows). The
refusal names such stretches, and what to do, where it said only "record again". Of the other twelve BROAD trials
only broad_24 (judging, not refused) has a stretch beyond SEGMENT_SIGMAS (its rests, 1.9 % below: 4.8-4.9 sigma);
an attached magnet's phase (broad_33, 35) is not one: it changes every direction it visits, so its visits are their
own reference.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.arrays import row_norms
from ..core.errors import FitRefused
from ..quality import figures as quality
from .prediction import STRUCTURE_WINDOW_S

#: a stretch shorter than this is a few attitudes, not a place the sensor was kept in (s)
SEGMENT_MIN_S = 5.0
#: a visit departs where its |field| differs from the median of the other visits of its direction by more than this
#: many robust standard deviations of every visit's departure (the file's own spread between visits of one direction):
#: a normal departure exceeds 4 sigma with probability 6e-5, and a file has a few visits of SEGMENT_MIN_S or more
SEGMENT_SIGMAS = 4.0
#: a visit of one field direction: consecutive 1-s windows whose mean directions stay this close to its first (deg;
#: well inside a coverage cell, whose directions lie within ~16 deg of its centre)
VISIT_DEG = 10.0
#: the other visits needed to tell which visit is the odd one (with one other, either of the two could be)
MIN_OTHER_VISITS = 2


def _visits(r: np.ndarray, b: np.ndarray, t_s: np.ndarray, window_s: float) -> dict[str, np.ndarray]:
    """Runs of consecutive ``window_s`` windows whose mean field directions stay within VISIT_DEG of the run's
    first (a rest is one visit however its noise dithers across a cell's edge; a turn moves on each window): each
    visit's mean radial residual (of its rows), first and last time, and the coverage cell of its mean direction."""
    win = np.floor((t_s - t_s[0]) / window_s).astype(np.int64)
    win = np.unique(win, return_inverse=True)[1]
    direction = np.stack([np.bincount(win, weights=b[:, j]) for j in range(3)], 1)
    unit = direction / np.maximum(row_norms(direction), np.finfo(float).tiny)[:, None]
    visit = np.zeros(unit.shape[0], dtype=np.int64)
    first, cos_visit = unit[0], math.cos(math.radians(VISIT_DEG))
    for w in range(1, unit.shape[0]):   # one step per window (a second), not per row
        if float(unit[w] @ first) < cos_visit:
            first = unit[w]
            visit[w] = visit[w - 1] + 1
        else:
            visit[w] = visit[w - 1]
    rows = visit[win]
    n_rows = np.bincount(rows).astype(np.float64)
    start = np.full(visit[-1] + 1, np.inf)
    end = np.full(visit[-1] + 1, -np.inf)
    np.minimum.at(start, rows, t_s)
    np.maximum.at(end, rows, t_s)
    sums = np.stack([np.bincount(rows, weights=b[:, j]) for j in range(3)], 1)
    return {"mean": np.bincount(rows, weights=r) / n_rows, "first_s": start, "last_s": end,
            "cell": quality.cell_index(sums), "rows": n_rows}


def departures(field_body: np.ndarray, t_s: np.ndarray, field_strength: float,
               window_s: float = STRUCTURE_WINDOW_S) -> dict[str, np.ndarray]:
    """Each visit of a field direction (``_visits``) and its departure (radial, share of ``field_strength``) from the
    median of the other visits of its cell (each visit once: a long rest is one attitude, not many), NaN where its
    cell has fewer than MIN_OTHER_VISITS other visits."""
    b = np.asarray(field_body, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    r = row_norms(b) / field_strength - 1.0
    ok = np.isfinite(r) & np.isfinite(t)
    if not ok.any():
        return {k: np.zeros(0) for k in ("mean", "first_s", "last_s", "cell", "rows", "departure")}
    v = _visits(r[ok], b[ok], t[ok], window_s)
    d = np.full(v["mean"].size, np.nan)
    for c in np.unique(v["cell"]):
        members = np.flatnonzero(v["cell"] == c)
        if members.size <= MIN_OTHER_VISITS:
            continue
        for k in members:
            d[k] = v["mean"][k] - float(np.median(v["mean"][members[members != k]]))
    v["departure"] = d
    return v


def other_field_stretches(field_body: np.ndarray, t_s: np.ndarray | None, field_strength: float) -> list[dict]:
    """The stretches (at least SEGMENT_MIN_S long) whose |field| departs from the other visits of their direction by
    more than SEGMENT_SIGMAS robust standard deviations of all visits' departures: [{start_s, end_s, departure_pct}],
    in time order, at the recording's own time stamps (those a user cuts the file by); [] without time stamps or
    with too few visits to judge."""
    if t_s is None or int(np.sum(np.isfinite(np.asarray(t_s, dtype=np.float64)))) < 3:
        return []
    v = departures(field_body, t_s, field_strength)
    d = v["departure"]
    known = np.isfinite(d)
    if known.sum() < 3 * MIN_OTHER_VISITS:
        return []
    sigma = 1.4826 * float(np.median(np.abs(d[known] - np.median(d[known]))))
    long = (v["last_s"] - v["first_s"]) >= SEGMENT_MIN_S
    odd = np.flatnonzero(known & long & (np.abs(d) > SEGMENT_SIGMAS * sigma))
    return [{"start_s": float(v["first_s"][k]), "end_s": float(v["last_s"][k]),
             "departure_pct": 100.0 * float(d[k])} for k in odd if math.isfinite(float(d[k]))]


def stretches_text(stretches: list[dict]) -> str:
    """'t 0-37 s (|field| 4.6 % below), t 157-199 s (...)' for a refusal."""
    return ", ".join(f"t {s['start_s']:.0f}-{s['end_s']:.0f} s (|field| {abs(s['departure_pct']):.1f} % "
                     f"{'below' if s['departure_pct'] < 0 else 'above'})" for s in stretches)


def longest_between(stretches: list[dict], first_s: float, last_s: float) -> tuple[float, float]:
    """The longest span of the file (``first_s``-``last_s``) outside the stretches: what is left to calibrate on."""
    edges = [first_s] + [e for st in sorted(stretches, key=lambda st: st["start_s"])
                         for e in (st["start_s"], st["end_s"])] + [last_s]
    spans = [(edges[i], edges[i + 1]) for i in range(0, len(edges), 2)]
    return max(spans, key=lambda span: span[1] - span[0])


def named_in(refused: FitRefused, stretches: list[dict], t_s: np.ndarray | None = None) -> FitRefused:
    """``refused`` (its own class: ``refusal.IdentityRefused`` stays final) with the stretches named and what to do
    (with the time stamps ``t_s``: the longest span left between them); itself where there are none."""
    if not stretches:
        return refused
    keep = ""
    if t_s is not None:
        lo, hi = longest_between(stretches, float(np.nanmin(t_s)), float(np.nanmax(t_s)))
        keep = f", e.g. keep t {math.ceil(lo):.0f}-{math.floor(hi):.0f} s"
    return type(refused)(
        f"{refused}; of what it leaves, {stretches_text(stretches)} read another |field| than the same sensor "
        "directions at other times of the file: recorded in another field (near steel or a magnet?), which no "
        f"calibration of the sensor describes: calibrate without those rows (cut them from the file{keep})")


__all__ = ["SEGMENT_MIN_S", "SEGMENT_SIGMAS", "VISIT_DEG", "MIN_OTHER_VISITS", "departures", "other_field_stretches",
           "stretches_text", "longest_between", "named_in"]
