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
from the other visits of their direction by -4.5 and -5.1 % (6.9 and 7.7 robust sigma of every visit's
departure, 0.66 %); without them (t 37-157 s, what the refusal says to keep) auto hands out full-accel at 1.57 deg
predicted (the lag's 1.10 in it), realised 1.63 on that span's last 40 % (in-sample: the fit saw those rows). The
refusal names such stretches, and what to do first, where it said only "record again" -- only where they matter to
it (``named_in``: the misfit part dominates the figure and their rows carry enough of it), so that a refusal for
too few orientations is not handed a cut that would not change it (ckexplorer at 0.6 deg: five 10-36-row stretches
at 4.1-4.6 sigma moved 0.665 deg to 0.656 when cut). Of the other twelve BROAD trials only broad_24 (judging, not
refused: it played no part in SEGMENT_SIGMAS) has a visit near SEGMENT_SIGMAS (its rests, 1.9 % below: 4.4-5.2
sigma under its accepted calibration); an attached magnet's phase (broad_33, 35) is not one: it changes every
direction it visits, so its visits are their own reference.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.arrays import row_norms
from ..core.errors import FitRefused
from ..data.quality_record import misfit_measures
from ..io.csv import TIME_IS_SAMPLE_INDEX, TIME_UNIT
from ..quality import figures as quality
from .prediction import STRUCTURE_WINDOW_S

#: a stretch shorter than this is a few attitudes, not a place the sensor was kept in (s)
SEGMENT_MIN_S = 5.0
#: nor one of fewer rows: the reader takes a time column as seconds where its spacing is a plausible rate, so a
#: sample index (ckexplorer's t, spacing 1: read as 1 Hz) makes SEGMENT_MIN_S five rows, a few samples' noise; 50
#: rows average the noise to a seventh of one row's (broad_01's rests are 2643 and 3020 rows)
SEGMENT_MIN_ROWS = 50
#: a visit departs where its |field| differs from the median of the other visits of its direction by more than this
#: many robust standard deviations of every visit's departure (the file's own spread between visits of one
#: direction). Set on the tuning recordings (benchmarks/real/manifest.toml), each with its accepted (or a forced
#: sphere) calibration: broad_01's rests depart by 6.4-7.7 sigma and carry its misfit; the largest elsewhere,
#: ckexplorer's 4.1-4.6 sigma (five 10-36-row stretches whose cut moves its 0.665 deg to 0.656) and broad_16's 4.4,
#: do not; 5.5 lies between. The departures have heavier tails than a normal's (ckexplorer: 5 of 431 beyond 4).
SEGMENT_SIGMAS = 5.5
#: the stretches are named only where the refusal is about them: the stated figure's misfit part carries at least
#: this share of its square ...
MISFIT_DOMINATES = 0.5
#: ... and without their rows (their share of the calibrated field's squared radial residual taken out of the misfit
#: part, not refitted: a refit without them does better, so this is a lower bound) the stated figure drops by at
#: least this share. Tuning: ckexplorer's five 4-5-sigma stretches, 2 % (0.665 -> 0.650 deg estimated; cut and
#: refitted 0.656); broad_01's rests, 14 % under its full fit (2.63 -> 2.26), 37 % as it stands (5.51 -> 3.47; cut
#: and refitted, auto states 1.57)
MATERIAL_DROP = 0.1
#: "keep t a-b s" is said where that span holds at least this share of the file; else the stretches are cut each
KEEP_SHARE_MIN = 0.5
#: formats a user cannot cut rows from: ``compasscal extract`` writes them as CSV first
BINARY_FORMATS = ("ulog", "dataflash", "tlog", "rosbag")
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
    """The stretches (at least SEGMENT_MIN_S long and SEGMENT_MIN_ROWS rows) whose |field| departs from the other
    visits of their direction by more than SEGMENT_SIGMAS robust standard deviations of all visits' departures:
    [{start_s, end_s, departure_pct}], in time order, at the recording's own time stamps (those a user cuts the file
    by); [] without time stamps or with too few visits to judge."""
    if t_s is None or int(np.sum(np.isfinite(np.asarray(t_s, dtype=np.float64)))) < 3:
        return []
    v = departures(field_body, t_s, field_strength)
    d = v["departure"]
    known = np.isfinite(d)
    if known.sum() < 3 * MIN_OTHER_VISITS:
        return []
    sigma = 1.4826 * float(np.median(np.abs(d[known] - np.median(d[known]))))
    long = ((v["last_s"] - v["first_s"]) >= SEGMENT_MIN_S) & (v["rows"] >= SEGMENT_MIN_ROWS)
    odd = np.flatnonzero(known & long & (np.abs(d) > SEGMENT_SIGMAS * sigma))
    return [{"start_s": float(v["first_s"][k]), "end_s": float(v["last_s"][k]),
             "departure_pct": 100.0 * float(d[k])} for k in odd if math.isfinite(float(d[k]))]


def span_text(lo: float, hi: float, time_unit: str | None = None) -> str:
    """'t 37-157 s', or 'samples 37-157' where the time column is a sample index (``time_unit``:
    ``io.csv.TIME_IS_SAMPLE_INDEX``, what the reader recorded in ``metadata[TIME_UNIT]``; its values read as s)."""
    return f"samples {lo:.0f}-{hi:.0f}" if time_unit == TIME_IS_SAMPLE_INDEX else f"t {lo:.0f}-{hi:.0f} s"


def labels(metadata: dict) -> dict[str, str | None]:
    """``named_in``'s words for a recording, from its reader's ``metadata``: its format and its time's unit."""
    return {"source_format": metadata.get("format"), "time_unit": metadata.get(TIME_UNIT)}


def stretches_text(stretches: list[dict], time_unit: str | None = None) -> str:
    """'t 0-37 s (|field| 4.5 % below), t 157-199 s (...)' for a refusal ('samples 0-37 (...)': ``span_text``)."""
    return ", ".join(f"{span_text(s['start_s'], s['end_s'], time_unit)} (|field| {abs(s['departure_pct']):.1f} % "
                     f"{'below' if s['departure_pct'] < 0 else 'above'})" for s in stretches)


def longest_between(stretches: list[dict], first_s: float, last_s: float) -> tuple[float, float]:
    """The longest span of the file (``first_s``-``last_s``) outside the stretches: what is left to calibrate on."""
    edges = [first_s] + [e for st in sorted(stretches, key=lambda st: st["start_s"])
                         for e in (st["start_s"], st["end_s"])] + [last_s]
    spans = [(edges[i], edges[i + 1]) for i in range(0, len(edges), 2)]
    return max(spans, key=lambda span: span[1] - span[0])


def keep_text(stretches: list[dict], t_s: np.ndarray, time_unit: str | None = None) -> str:
    """What to keep: the longest span between the stretches (``longest_between``) with its share of the file where it
    holds at least KEEP_SHARE_MIN of it, else "each of them" (cut each: keeping one span would throw most away); the
    span in the time column's unit (``span_text``)."""
    t = np.asarray(t_s, dtype=np.float64)
    t = t[np.isfinite(t)]   # a non-finite stamp is no edge of the file
    first, last = float(t.min()), float(t.max())
    lo, hi = longest_between(stretches, first, last)
    kept = (hi - lo) / (last - first) if last > first else 0.0
    span = span_text(math.ceil(lo), math.floor(hi), time_unit)
    if kept >= KEEP_SHARE_MIN:
        return f"e.g. keep {span}, {100 * kept:.0f} % of the file"
    return f"each of them: the longest span between them, {span}, holds only {100 * kept:.0f} % of the file"


def misfit_share(field_body: np.ndarray, t_s: np.ndarray, field_strength: float, stretches: list[dict]) -> float:
    """The stretches' rows' share of the calibrated field's squared radial residual (about the file's median |field|,
    over the rows with finite field and time): what cutting them takes out of the misfit."""
    t = np.asarray(t_s, dtype=np.float64)
    r = row_norms(np.asarray(field_body, dtype=np.float64)) / field_strength
    ok = np.isfinite(r) & np.isfinite(t)
    if not ok.any():
        return 0.0
    sq = (r[ok] - np.median(r[ok])) ** 2
    inside = np.zeros(sq.size, dtype=bool)
    for st in stretches:
        inside |= (t[ok] >= st["start_s"]) & (t[ok] <= st["end_s"])
    total = float(sq.sum())
    return float(sq[inside].sum()) / total if total > 0 else 0.0


def misfit_part(pred: dict) -> tuple[float | None, float]:
    """(the figure --max-heading-error judges, its misfit part: the largest misfit measure and the residual beyond
    the noise, in quadrature) at the attitude it is judged at (``refusal.check_stated``'s)."""
    stated = quality.judged_heading_error_deg(pred)
    level, tilt30 = pred.get("level"), pred.get("tilt30")
    key = "tilt30" if tilt30 is not None and (level is None or tilt30 > level) else "level"
    largest = max(misfit_measures(pred, key).values(), default=0.0)
    beyond = pred.get("from_residual_beyond_noise")
    return stated, math.hypot(largest, float(beyond) if isinstance(beyond, (int, float)) and beyond == beyond else 0.0)


def named_in(refused: FitRefused, field_body: np.ndarray, t_s: np.ndarray | None, field_strength: float,
             pred: dict, source_format: str | None = None, time_unit: str | None = None) -> FitRefused:
    """``refused`` (its own class: ``refusal.IdentityRefused`` stays final) with the stretches recorded in another
    field (``other_field_stretches`` of the calibrated ``field_body``) named and what to do first, where they matter
    to it: the misfit part dominates the stated figure (MISFIT_DOMINATES) and taking their share out of it lowers the
    figure materially (MATERIAL_DROP); else ``refused`` itself (its own advice stands alone). ``source_format``,
    ``time_unit``: the recording's (``labels``), for what to cut and in which unit to say where."""
    stretches = other_field_stretches(field_body, t_s, field_strength)
    stated, misfit = misfit_part(pred)
    if not stretches or t_s is None or stated is None or not stated > 0 or misfit ** 2 < MISFIT_DOMINATES * stated ** 2:
        return refused
    share = misfit_share(field_body, t_s, field_strength, stretches)
    after = math.sqrt(max(stated ** 2 - share * misfit ** 2, 0.0))
    if after > (1.0 - MATERIAL_DROP) * stated:
        return refused
    cut = ("write the log as CSV with compasscal extract, then cut them from that file" if source_format in
           BINARY_FORMATS else "cut them from the file")
    where, which = keep_text(stretches, t_s, time_unit), stretches_text(stretches, time_unit)
    return type(refused)(
        f"{refused}. Before any of that: in this calibration's field, {which} read another |field| than "
        "the same sensor directions at other times of the file: recorded in another field (near steel or a "
        f"magnet?), which no calibration of the sensor describes; they carry {100 * share:.0f} % of its squared "
        f"|field| misfit, and without them the figure would be about {after:.2g} deg (estimated from that share, "
        f"not refitted): calibrate without those rows first ({cut}, {where})")


__all__ = ["SEGMENT_MIN_S", "SEGMENT_MIN_ROWS", "SEGMENT_SIGMAS", "MISFIT_DOMINATES", "MATERIAL_DROP",
           "KEEP_SHARE_MIN", "BINARY_FORMATS", "VISIT_DEG", "MIN_OTHER_VISITS", "departures", "other_field_stretches",
           "span_text", "labels", "stretches_text", "longest_between", "keep_text", "misfit_share", "misfit_part",
           "named_in"]
