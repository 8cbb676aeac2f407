"""Real-data benchmark (issues 12, 20): every recording with a reference in ../shared/data, every method, one scoring.

Run:  .venv/bin/python benchmarks/real/bench_real.py [--quick] [--write FILE | --no-write]
(prints Markdown; writes benchmarks/real/results.md by default; progress on stderr)

Split (``manifest.toml``, chosen by rule before any result): thresholds are set on the *tuning* recordings only;
the *judging* recordings judge them. Both tables are printed, judging first; the targets are evaluated per set.

Protocol, every recording: fit on the first 60 % of the samples (contiguous, in time), score on the remaining 40 %.
Every method is fitted on the same part and scored on the same samples the same way (``scoring.py``):

* compasscal ``auto`` (``run_calibration(rec)``, what a new user gets) and each model (``model=sphere``, ``axis``,
  ``full``, ``full-accel``), as exported with ``--rotation custom`` (the Calibration's offset and matrix);
* ``auto, default export``: auto as the default ``export`` (``--rotation auto``, ``enum`` here) writes it -- the nearest orientation
  entry, the rest of the fitted rotation dropped -- or that export's refusal (it refuses when the dropped part's worst
  heading error at level, with auto's own predicted error in quadrature (``export.rotation.written_error``), exceeds
  ``ExportOptions.max_heading_error_deg``, 3 deg); target (b) is also stated for it;
* ``as logged``: identity (BROAD is calibrated by its maker; the other sets are raw);
* peers (``benchmarks/peers/``): ``plain ellipsoid`` (10-parameter least-squares quadric), ``Fang 2011`` (Fang et
  al., IEEE TIM 60(6) 2011, constrained least squares, as in the MAGYC package), ``Fang 2011 + alignment`` (where
  there is an accelerometer: that ellipsoid, then the rotation into the accelerometer's axes from the dot-product
  invariance on the fitting part's quasi-static samples, ``peers/fang_joint.py``), and on the car the ``2-D ellipse``
  in the level plane and compasscal's ``turn-only`` (``compasscal vehicle --method turn-only``; it refuses the car at
  the default --max-heading-error (its prediction is above 3 deg), so it is scored accepted at --max-heading-error 20). On the car, turn-only is compasscal's
  answer (``calibrate`` refuses a yaw-only turn and names it), so targets (b) and (c) judge it; the 2-D ellipse is
  fitted in turn-only's level frame (the same frame for both) and, as ``2-D ellipse (own frame)``, in the frame a user
  without compasscal takes (the fitting part's still samples); (b) is judged against the better of the two. A table
  fits both methods in every level frame a user could take, with the frame's 1-sigma and what it costs in heading
  (``scoring.car_frame_rows``). Full-sphere sets are scored by the dip angle's scatter over at least
  ``scoring.MIN_DIP_SAMPLES`` quasi-static held-back samples, else by the field scatter.

Headline table: as the firmware applies it -- no lag for any method (ArduPilot takes none). Second table: every
method with the same measured magnetometer lag removed (one lag per recording, see ``scoring.py``). *lag cost*: the
heading error the unexported lag causes at the recording's own turn rates (RMS of heading rate x lag).

Scores:
* BROAD (optical truth): heading of the calibrated field with the optical pitch/roll (``heading_from_rotation``)
  against the optical yaw, the circular mean of (heading - reference) removed per method (the optical frame's north
  is not magnetic north). Samples without optical attitude or with |pitch| >= 88 deg are not scored.
* VN-100 car: heading with the constant static level frame against the VN-100's own yaw (its ~180 deg offset
  removed the same way); the 60/40 split is applied to the circling part.
* heading RMS and p95 per sample; *realised* = compasscal's answer's (auto; on the car turn-only) held-back heading
  error with only the white sample noise removed: sqrt(rms^2 - floor^2), *floor* the white noise's std measured on
  that error from successive differences (1.4826 MAD(d) / sqrt(2), robust to fast rotation, ``realdata.white_floor``; tested on simulated white noise
  plus a known slow error in tests/benchmarks_real/test_scoring.py). Realised contains the calibration's error and
  whatever else persists from one sample to the next: the unexported lag's back-and-forth (the headline applies no
  lag; the prediction carries a lag term), attitude-dependent error in fast rotation, the reference's error.
  *1-s means*: the RMS of the 1-s bin means of the same error (realised's former definition, referee finding on
  issue 20: it also averages away every error that changes within a second), printed beside it, not judged.
  *predicted* = max(level, tilt30) of auto's ``quality.predicted_heading_error_deg``, the
  predicted part only (the assumed mounting-rotation term apart); ratio = realised / predicted. In the lag-removed
  table realised has the lag removed and predicted is that figure less its lag part, sqrt(pred^2 - from_lag^2).
* full-sphere sets without heading truth: held-back dip-angle std (deg) / field scatter (%); the targets use the dip
  std where an accelerometer exists, else the field scatter as an angle (100 % = 1 rad).
* attached-magnet trials (33, 35): the magnet phase is found from the data; the 60/40 protocol is repeated inside it.

Targets (issue 20, per set, headline scoring): (a) auto calibrates wherever the plain ellipsoid's heading RMS < 5 deg;
(b) auto <= the best peer or baseline + 0.1 deg; (c) realised <= 2x predicted on >= 80 % of the recordings with
heading truth where auto calibrates, never > 5x: a prediction of the calibration error, sample noise apart. The
other side is printed beside it, not a target: how many over-predict by more than 2x (realised < predicted / 2,
"pass (over)" in the (c) column), which passes (c) but tells a user less than it could.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from compasscal import read_recording  # noqa: E402
from compasscal.core.atomic import write_text_atomic  # noqa: E402
from compasscal.data.axes import remap  # noqa: E402
from compasscal.data.calibration import Calibration  # noqa: E402
from compasscal.pipeline.attitudes import YAW_ONLY_TILT_ROTATION_SHARE, horizontal_rotation_share  # noqa: E402

import scoring as S  # noqa: E402
from scoring import predicted_deg  # noqa: E402
from realdata import REAL, body_to_ned, data_relative, static_level, yaw_pitch_tilt  # noqa: E402

FIT_FRACTION = 0.6
GIMBAL_EXCLUDE_DEG = 88.0
#: the magnet phase: 1-s windows whose median |m| is this far from the magnet-free rest at the start
MAGNET_DEVIATION_UT = 2.5
MAGNET_REST_S = 10.0
#: targets of issue 20
PLAIN_OK_DEG = 5.0
TOLERANCE_DEG = 0.1
RATIO_OK, RATIO_SHARE, RATIO_NEVER = 2.0, 0.8, 5.0
#: the other side, reported, not a target: realised below predicted / RATIO_OK over-predicts
RATIO_OVER = 1.0 / RATIO_OK
CAR_TURN_START_DEG = 45.0
QUICK = ("broad_02", "broad_09", "broad_33 magnet phase", "vn100 car", "ckexplorer")


@dataclass
class Case:
    """One scored recording: what to fit on, what to score on, and how to score."""

    name: str
    kind: str                       # "optical" | "car" | "scatter"
    fit: object                     # Recording (the fitting part)
    score: object                   # Recording (the held-back part)
    truth: dict = field(default_factory=dict)
    magnet_phase: bool = False
    note: str = ""


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------------- recordings
def broad_paths() -> list[Path]:
    main = [REAL / "broad_02_undisturbed_slow_rotation_B.csv"]
    more = sorted(p for p in (REAL / "broad").glob("broad_*.csv") if not p.name.endswith(".ref.csv"))
    return main + more


def split(n: int, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
    idx = np.arange(n)
    k = start + int(round(FIT_FRACTION * (n - start)))
    return (idx >= start) & (idx < k), idx >= k


def magnet_phase(rec) -> tuple[int, int] | None:
    """(first, last + 1) sample of the span whose 1-s median |m| departs from the magnet-free rest at the start."""
    t, norm = rec.t_s, np.linalg.norm(rec.mag, axis=1)
    rest = float(np.median(norm[t < t[0] + MAGNET_REST_S]))
    win = np.floor((t - t[0]) / 1.0).astype(int)
    med = np.array([np.median(norm[win == w]) for w in range(win.max() + 1)])  # ~170 windows, not per sample
    off = np.flatnonzero(np.abs(med - rest) > MAGNET_DEVIATION_UT)
    if off.size == 0:
        return None
    lo, hi = np.flatnonzero(win == off[0])[0], np.flatnonzero(win == off[-1])[-1] + 1
    return int(lo), int(hi)


def optical_case(name: str, rec, q: np.ndarray, rows: np.ndarray, magnet: bool = False, note: str = "") -> Case:
    sub, qs = rec.select(rows), q[rows]
    fit_rows, score_rows = split(len(sub))
    R = body_to_ned(qs[score_rows])
    yaw, pitch, _ = yaw_pitch_tilt(R)
    valid = np.all(np.isfinite(qs[score_rows]), axis=1) & (np.abs(pitch) < GIMBAL_EXCLUDE_DEG)
    return Case(name, "optical", sub.select(fit_rows), sub.select(score_rows),
                {"R": R, "yaw": yaw, "valid": valid}, magnet, note)


def load_cases(quick: bool) -> list[Case]:
    cases: list[Case] = []
    for path in broad_paths():
        short = "_".join(path.stem.split("_")[:2])
        if quick and not any(q.startswith(short) for q in QUICK):
            continue
        rec = remap(read_recording(path, units="uT"), "flu")
        ref = np.genfromtxt(path.with_suffix(".ref.csv"), delimiter=",", names=True)
        q = np.column_stack([ref["qw"], ref["qx"], ref["qy"], ref["qz"]])
        every = np.ones(len(rec), dtype=bool)
        if not quick or short in QUICK:
            cases.append(optical_case(short, rec, q, every))
        if "attached_magnet" in path.stem:
            span = magnet_phase(rec)
            if span is not None:
                rows = np.zeros(len(rec), dtype=bool)
                rows[span[0]:span[1]] = True
                cases.append(optical_case(f"{short} magnet phase", rec, q, rows, magnet=True,
                                          note=f"t {rec.t_s[span[0]]:.0f}-{rec.t_s[span[1] - 1]:.0f} s"))
    car = REAL / "vn100_car_circles_aryaman.csv"
    if car.exists():
        rec = read_recording(car, units="gauss")
        ref = np.genfromtxt(car.with_suffix(".ref.csv"), delimiter=",", names=True)
        yaw_un = np.degrees(np.unwrap(np.radians(ref["yaw_deg"])))
        start = int(np.argmax(np.abs(yaw_un - yaw_un[0]) > CAR_TURN_START_DEG))
        fit_rows, score_rows = split(len(rec), start)
        pitch, roll, _ = static_level(rec)
        cases.append(Case("vn100 car", "car", rec.select(fit_rows), rec.select(score_rows),
                          {"yaw": ref["yaw_deg"][score_rows], "pitch": pitch, "roll": roll, "whole": rec,
                           "valid": np.ones(int(score_rows.sum()), dtype=bool)},
                          note=f"circling part from t {rec.t_s[start]:.0f} s"))
    for name, units in (("ckexplorer_acc_mag_log", None), ("tomisuarez_qmc5883l_filtered_raw", None),
                        ("magcal_fixture_ab", None), ("magcal_fixture_bh", None)):
        short = name.split("_")[0] if name.startswith(("ck", "tomi")) else name
        if quick and short not in QUICK:
            continue
        rec = read_recording(REAL / f"{name}.csv", units=units)
        fit_rows, score_rows = split(len(rec))
        cases.append(Case(short, "scatter", rec.select(fit_rows), rec.select(score_rows)))
    return cases


# ---------------------------------------------------------------------------------------------------- targets
def evaluate(case: Case, manifest: dict[str, str]) -> dict:
    """Every method's calibration and both scorings on one case, and the targets (on the headline scoring)."""
    cals = S.calibrations(case)
    lag = S.measured_lag_s(case, cals)
    res = {"case": case, "set": S.set_of(case.name, manifest), "cals": cals, "lag_ms": 1e3 * lag,
           "scores": {}, "scores_lag": {}, "lag_cost": S.lag_cost(case, lag)}
    for name, cal in cals.items():
        if isinstance(cal, Calibration):
            res["scores"][name] = S.score(case, cal)
            if np.isfinite(lag):
                res["scores_lag"][name] = S.score(case, cal, lag)
    sc, auto = res["scores"], cals[S.auto_name(case)]
    plain = sc.get("plain ellipsoid", {}).get("rms", np.inf)
    res["a"] = isinstance(auto, Calibration) or not plain < PLAIN_OK_DEG
    base = {m: sc[m]["rms"] for m in S.PEERS if m in sc and np.isfinite(sc[m]["rms"])}
    res["best_peer"] = min(base, key=base.get) if base else None
    res["pred"], res["ratio"], res["b"] = np.nan, np.nan, None
    res["pred_no_lag"], res["ratio_lag"] = np.nan, np.nan
    if isinstance(auto, Calibration):
        if base:
            res["b"] = bool(sc[S.auto_name(case)]["rms"] <= base[res["best_peer"]] + TOLERANCE_DEG)
            if S.auto_name(case) == "auto":
                # the same target for what the default export writes (a refused export misses it)
                d = sc.get(S.DEFAULT_EXPORT, {}).get("rms", np.inf)
                res["b_default"] = bool(d <= base[res["best_peer"]] + TOLERANCE_DEG)
        res["pred"] = predicted_deg(auto, level_only=case.kind == "car")
        res["pred_no_lag"] = predicted_deg(auto, level_only=case.kind == "car", without_lag=True)
        if case.kind != "scatter" and res["pred"] > 0:
            res["ratio"] = sc[S.auto_name(case)]["realised"] / res["pred"]
        mine_lag = res["scores_lag"].get(S.auto_name(case))
        if case.kind != "scatter" and mine_lag and res["pred_no_lag"] > 0:
            # the lag-removed table: its realised (the lag's part removed) against the prediction less its lag part
            res["ratio_lag"] = mine_lag["realised"] / res["pred_no_lag"]
    # what the unexported lag costs: auto's headline RMS minus its lag-removed RMS (the best peer's where auto refuses)
    if case.kind == "car":
        res["frame_rows"] = S.car_frame_rows(case, cals)
    who = S.auto_name(case) if S.auto_name(case) in sc else res["best_peer"]
    if case.kind != "scatter" and who in sc and who in res["scores_lag"]:
        res["lag_cost_measured"] = sc[who]["rms"] - res["scores_lag"][who]["rms"]
        res["lag_cost_of"] = who
    return res


def fmt(x, p: int = 2) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.{p}f}"


def flag(v) -> str:
    return "n/a" if v is None else ("pass" if v else "**FAIL**")


def short_reason(text: str) -> str:
    if text.startswith("failed"):
        return "failed"
    t = text.split(": ", 1)[-1]
    for key, label in (("yaw-only", "yaw-only"), ("cannot represent", "misfit"), ("too poorly", "pred. error"),
                       ("near-singular", "near-singular"), ("implausible field", "field strength"),
                       ("usable samples", "too few samples"), ("coverage", "coverage"), ("differ", "scales"),
                       ("predicted 1-sigma", "pred. error"), ("rotation loss", "rotation loss")):
        if key in t:
            return f"refused ({label})"
    return "refused"


def ratio_cell(ratio: float) -> str:
    """Target (c) for one recording, and its other side: "pass (over)" where realised < predicted / 2."""
    if not np.isfinite(ratio):
        return "n/a"
    return flag(ratio <= RATIO_OK) + (" (over)" if ratio < RATIO_OVER else "")


def cell(r: dict, m: str, key: str = "scores") -> str:
    c, sc, cals = r["case"], r[key], r["cals"]
    if m not in cals:
        return ""
    if m not in sc:
        return "-" if isinstance(cals[m], Calibration) else short_reason(cals[m])
    s = sc[m]
    if c.kind == "scatter":
        return f"{fmt(s['dip_std'])} / {fmt(s['scatter_pct'])} %"
    return fmt(s["rms"])


def table(results: list[dict], key: str) -> list[str]:
    cols = [m for m in S.METHODS if any(m in r["cals"] for r in results)]
    L = ["| recording | auto model | " + " | ".join(cols) + " | best peer | lag (ms) | lag cost (deg) "
         "| auto p95 | floor | realised | 1-s means | predicted | ratio | (a) | (b) | (c) |",
         "|---|---|" + "---:|" * len(cols) + "---|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---|"]
    for r in results:
        c, sc = r["case"], r[key]
        mine = S.auto_name(c)
        auto = r["cals"][mine]
        a_desc = (auto.model if mine == "auto" else f"vehicle {mine}") if isinstance(auto, Calibration) else \
            short_reason(auto)
        s = sc.get(mine, {})
        # the lag-removed table: its realised (the error without the unexported lag's part) against the prediction
        # without its lag part; (a) and (b) are the headline's verdicts in both tables
        ratio = r["ratio"] if key == "scores" else r["ratio_lag"]
        pred = r["pred"] if key == "scores" else r["pred_no_lag"]
        ratio_flag = ratio_cell(ratio)
        cost = (f"{fmt(r.get('lag_cost_measured', np.nan))} ({fmt(r['lag_cost'])})" if c.kind != "scatter"
                else "-")
        L.append(f"| {c.name} | {a_desc} | " + " | ".join(cell(r, m, key) for m in cols)
                 + f" | {r['best_peer'] or '-'} | {fmt(r['lag_ms'], 1)} | {cost} | {fmt(s.get('p95'))} | "
                 f"{fmt(s.get('floor'))} | {fmt(s.get('realised'))} | {fmt(s.get('realised_1s'))} | "
                 f"{fmt(pred)} | {fmt(ratio, 1)} | {flag(r['a'])} | "
                 f"{flag(r['b'])} | {ratio_flag} |")
    return L


def verdict(results: list[dict]) -> str:
    ratios = [r["ratio"] for r in results if np.isfinite(r["ratio"])]
    n_ok = sum(x <= RATIO_OK for x in ratios)
    misses = [f"{r['case'].name} ({S.auto_name(r['case'])} {r['scores'][S.auto_name(r['case'])]['rms']:.2f} vs "
              f"{r['best_peer']} "
              f"{r['scores'][r['best_peer']]['rms']:.2f})" for r in results if r["b"] is False]
    refused = [r["case"].name for r in results if not r["a"]]
    default = [r for r in results if r.get("b_default") is not None]
    d_miss = [f"{r['case'].name} (" + (fmt(r['scores'][S.DEFAULT_EXPORT]['rms']) if S.DEFAULT_EXPORT in r["scores"]
                                      else short_reason(r["cals"].get(S.DEFAULT_EXPORT, ""))) + ")"
              for r in default if not r["b_default"]]
    return (f"Target (a) met on {sum(bool(r['a']) for r in results)} of {len(results)}"
            + (f" (misses: {', '.join(refused)})" if refused else "")
            + f"; (b) met on {sum(r['b'] is True for r in results)} of {sum(r['b'] is not None for r in results)} "
            "where auto calibrates" + (f" (misses: {'; '.join(misses)})" if misses else "")
            + f"; (b) for the default export (`--rotation auto`: the nearest orientation entry for a recording that is no autopilot log) met on {sum(r['b_default'] for r in default)} of "
            f"{len(default)}" + (f" (misses: {'; '.join(d_miss)})" if d_miss else "")
            + f"; (c) realised <= {RATIO_OK:g}x predicted on {n_ok} of {len(ratios)} "
            f"({100 * n_ok / max(len(ratios), 1):.0f} %, target >= {100 * RATIO_SHARE:.0f} %), above "
            f"{RATIO_NEVER:g}x on {sum(x > RATIO_NEVER for x in ratios)} (target 0)"
            + ratio_sides(results, ratios) + ".")


def lag_verdict(results: list[dict]) -> str:
    """(c)'s count in the lag-removed table: realised with the lag removed against the prediction less its lag part
    (not a target: the headline's (c) is)."""
    rows = [r for r in results if np.isfinite(r.get("ratio_lag", np.nan))]
    if not rows:
        return "no recording with heading truth where auto calibrates."
    ratios = [r["ratio_lag"] for r in rows]
    n_ok = sum(x <= RATIO_OK for x in ratios)
    miss = [f"{r['case'].name} {r['ratio_lag']:.1f}x" for r in rows if r["ratio_lag"] > RATIO_OK]
    over = [r["case"].name for r in rows if r["ratio_lag"] < RATIO_OVER]
    return (f"(c) realised (lag removed) <= {RATIO_OK:g}x the prediction less its lag part on {n_ok} of {len(ratios)} "
            f"({100 * n_ok / len(ratios):.0f} %)" + (f" (misses: {', '.join(miss)})" if miss else "")
            + f", above {RATIO_NEVER:g}x on {sum(x > RATIO_NEVER for x in ratios)}; realised < predicted / "
            f"{RATIO_OK:g} on {len(over)}" + (f" ({', '.join(over)})" if over else "")
            + f"; ratio {min(ratios):.2f}-{max(ratios):.2f}" + "".join(S.lag_offsets(rows, RATIO_OK)) + "; not a target.")



def ratio_sides(results: list[dict], ratios: list[float]) -> str:
    """Target (c)'s other side and its definition: over-predictions (realised < predicted / 2), the ratios' range,
    how much larger than realised (white floor removed) compasscal's per-sample RMS is, and (c) by 1-s means."""
    if not ratios:
        return ""
    over = [r["case"].name for r in results if np.isfinite(r["ratio"]) and r["ratio"] < RATIO_OVER]
    mine = [r["scores"][S.auto_name(r["case"])] for r in results if np.isfinite(r["ratio"])]
    sample = [m["rms"] / m["realised"] for m in mine if m["realised"] > 0]
    pred = [r.get("pred", np.nan) for r in results if np.isfinite(r["ratio"])]
    by_1s = [m.get("realised_1s", np.nan) / p for m, p in zip(mine, pred)]
    by_1s = [x for x in by_1s if np.isfinite(x)]
    return (f"; realised < predicted / {RATIO_OK:g} (over-predicted) on {len(over)} of {len(ratios)}"
            + (f" ({', '.join(over)})" if over else "")
            + f"; ratio {min(ratios):.2f}-{max(ratios):.2f}"
            + (f"; realised is the per-sample error with the white floor removed: compasscal's per-sample RMS is "
               f"{min(sample):.1f}-{max(sample):.1f}x it" if sample else "")
            + (f"; by 1-s means (not judged) within {RATIO_OK:g}x on {sum(x <= RATIO_OK for x in by_1s)} of "
               f"{len(by_1s)}, ratio {min(by_1s):.2f}-{max(by_1s):.2f}" if by_1s else ""))


def notes(results: list[dict]) -> list[str]:
    L = []
    for r in results:
        c = r["case"]
        for m, cal in r["cals"].items():
            if isinstance(cal, str):
                L.append(f"- {c.name}, {m}: {data_relative(cal)}")
        auto = r["cals"]["auto"]
        if isinstance(auto, Calibration):
            rot = (auto.quality or {}).get("rotation_deg")
            own = (auto.quality or {}).get("mag_lag_s")
            L.append(f"- {c.name}, auto = {auto.model}" + (f" (rotation {rot:.2f} deg)" if rot is not None else "")
                     + (f"; auto measured a lag of {1e3 * own:.1f} ms for itself (not applied in any table)"
                        if own else "") + (f"; {c.note}" if c.note else ""))
        elif c.note:
            L.append(f"- {c.name}: {c.note}")
        fj = r["cals"].get(S.FANG_JOINT)
        if isinstance(fj, Calibration) and "gravity_spread_deg" in (fj.metadata or {}):
            md = fj.metadata
            L.append(f"- {c.name}, {S.FANG_JOINT}: rotation {md['alignment_deg']:.1f} deg, dip {md['dip_deg']:.1f} "
                     f"deg from {md['n_static']} quasi-static samples whose gravity spreads "
                     f"{md['gravity_spread_deg']:.1f} deg RMS; intersection-angle scatter "
                     f"{md['angle_rms_at_identity_deg']:.2f} deg at R = I, "
                     f"{md['angle_rms_deg']:.2f} at the fit (the method's least-squares minimum; it has no "
                     "observability check, peers/fang_joint.py)")
        fit = c.fit
        if fit.gyro_rad_s is not None and fit.accel_mps2 is not None:
            share = horizontal_rotation_share(fit.accel_mps2, fit.gyro_rad_s)
            L.append(f"- {c.name}: the gyro says {100 * share:.0f} % of the rotation is about horizontal axes "
                     f"(yaw-only below {100 * YAW_ONLY_TILT_ROTATION_SHARE:.0f} %)")
    return L


def render(results: list[dict], elapsed: float, quick: bool) -> str:
    L = ["# Real-data benchmark (issues 12, 20)\n",
         f"Generated by `python benchmarks/real/bench_real.py{' --quick' if quick else ''}` in {elapsed:.0f} s "
         "(machine under load); protocol and definitions in the script's docstring. Fit on the first 60 %, scored "
         "on the last 40 %, every method the same way. Heading RMS (deg) per sample, offset to the reference "
         "removed per method; full-sphere sets: held-back dip-angle std (deg) / field scatter (%). *realised* (target "
         "(c)): auto's per-sample error with only the white sample noise removed, sqrt(RMS^2 - floor^2), *floor* "
         "the white noise's std from successive differences of that error; it keeps the unexported lag's error "
         "(the headline applies no lag) and any error that changes within a second; *1-s means*: the RMS of that "
         "error's 1-s bin means (the former realised, which averages those away), not judged; "
         "*predicted*: the prediction of that error (its predicted part, nothing assumed); (c) \"pass (over)\": "
         "realised < predicted / 2. *lag cost*: "
         "what the unexported lag costs, auto's headline heading RMS minus its lag-removed RMS (the best peer's "
         "where auto refuses); in brackets the heading rate x lag (RMS over the held-back part), which leaves out "
         "what the tilt rates add through the vertical field. The lag-removed scores resample the magnetometer by "
         "linear interpolation, which also averages a little of its noise (the same for every method). "
         "The split is `benchmarks/real/manifest.toml`: thresholds are set on the "
         "tuning recordings only; **the judging tables are the figures to quote**.\n"]
    for which in ("judging", "tuning"):
        part = [r for r in results if r["set"] == which]
        if not part:
            continue
        L += [f"## {which.capitalize()} set, as the firmware applies it (no lag for any method)\n"]
        L += table(part, "scores") + ["", f"**{which.capitalize()} set:** " + verdict(part), ""]
    for which in ("judging", "tuning"):
        part = [r for r in results if r["set"] == which]
        if part:
            L += [f"## {which.capitalize()} set, every method with the same measured lag removed\n",
                  "realised, predicted, ratio and (c) compare like with like in each table. Here: realised with the "
                  "measured lag removed from the magnetometer, against the prediction less its own lag part, "
                  "sqrt(predicted^2 - from_lag^2) with from_lag the part the recorded prediction carries (its parts "
                  "add in quadrature); not a target. The headline table: realised as the firmware applies it (the "
                  "lag left in) against the whole prediction, lag part included. (a) and (b) in this table are the "
                  "headline's verdicts.\n"]
            L += table(part, "scores_lag") + ["", f"**{which.capitalize()} set, lag removed:** " + lag_verdict(part),
                                              ""]
    for r in results:
        if "frame_rows" in r:
            L += [f"## {r['case'].name}: the level frame ({r['set']} set, as the firmware applies it)\n",
                  "compasscal's answer for a ground vehicle is `compasscal vehicle --method turn-only` (calibrate "
                  "refuses the yaw-only turn and names it); the 2-D ellipse peer is fitted in turn-only's level frame "
                  "(the two models alone) and in its own (the frame a user without compasscal takes: the fitting "
                  "part's still samples); (b) judges against the better. Below, both fitted in each level frame a user "
                  "could take, scored the same way; the frame's 1-sigma and what it costs in heading. Turn-only's "
                  "frame rule (the gyro's rotation axis) is set on simulated drives with a known tilted mount "
                  "(`tests/vehicle/test_level_frame.py`, `benchmarks/bench_vehicle.py`): there is no tuning car "
                  "recording, and this one judges.\n"] + r["frame_rows"] + [""]
    L += ["## Refusals and notes\n"] + notes(results)
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help=f"only {', '.join(QUICK)}")
    ap.add_argument("--write", default=str(Path(__file__).resolve().parent / "results.md"),
                    help="Markdown output (default benchmarks/real/results.md)")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    if not REAL.is_dir():
        print(f"the shared recordings are not at {REAL.resolve()} (../shared/data relative to the repository)",
              file=sys.stderr)
        return 2
    manifest = S.load_manifest()
    t0 = time.perf_counter()
    log("loading recordings ...")
    cases = load_cases(args.quick)
    results = []
    for k, case in enumerate(cases, 1):
        t1 = time.perf_counter()
        results.append(evaluate(case, manifest))
        log(f"[{k}/{len(cases)}] {case.name}: {time.perf_counter() - t1:.1f} s")
    text = render(results, time.perf_counter() - t0, args.quick)
    print(text)
    if not args.no_write:
        write_text_atomic(args.write, text)
        log(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
