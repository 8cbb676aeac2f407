"""Real-data benchmark (issue 12): every recording with a reference in ../shared/data, every method, the targets.

Run:  .venv/bin/python benchmarks/real/bench_real.py [--quick] [--compensate-lag] [--write FILE | --no-write]
(prints a Markdown table; writes benchmarks/real/results.md by default; progress on stderr)

Protocol, every recording: fit on the first 60 % of the samples (contiguous, in time), score on the remaining 40 %.

Methods:
* ``auto``: ``compasscal.run_calibration(rec)`` (the default a new user gets).
* ``full``: the magnetometer-only symmetric fit, ``run_calibration(model="full")`` (always magnetometer-only since
  issue 12; it measures the dip from the accelerometer for its prediction and compensates the lag like auto).
* ``as logged``: identity calibration (BROAD is calibrated by its maker; the other sets are raw).
* ``plain ellipsoid``: ``realdata.fit_ellipsoid_algebraic`` (least-squares quadric, a dozen lines of numpy).
* ``2-D ellipse`` (car only): ``realdata.horizontal_calibration`` in the static level frame.

Scores:
* BROAD (optical truth): heading of the calibrated field with the optical pitch/roll (``heading_from_rotation``;
  this isolates the calibration from the accelerometer's tilt error under hand-held motion) against the optical
  yaw. The optical frame's north is not magnetic north and the declination of the lab is unknown, so the circular
  mean of (heading - reference) over the held-back samples is removed, per method (a constant yaw error cannot be
  told from that unknown origin). Samples without optical attitude or with |pitch| >= 88 deg are not scored.
* VN-100 car: heading with the constant static level frame against the VN-100's own yaw; the ~180 deg offset
  between the two (the VN-100's magnetic reference, see eval_vn100_heading.py) is removed the same way. The car
  stands and drives straight for the first ~60 s: the 60/40 split is applied to the circling part (from the start
  of turning), the straight part before it is in neither.
* heading RMS and p95 per sample; *realised* = RMS of the 1-s bin means of the offset-free error (systematic part);
  *predicted* = max(level, tilt30) of the calibration's ``quality.predicted_heading_error_deg``; ratio = realised
  / predicted.
* timing: the BROAD magnetometer lags its gyro (and so the optical attitude, which is aligned with the gyro) by
  ~11 ms (``compasscal.estimators.timing.kinematic_lag_s``, printed per recording; auto measures and compensates it itself, ``quality["mag_lag_s"]``). By default every method is scored as logged (the
  lag is then part of every heading error); ``--compensate-lag`` scores every method with the held-back
  magnetometer resampled by the lag measured on the fitting part, which isolates the calibrations.
* full-sphere sets without heading truth: held-back field scatter (std |b| / mean |b|, %) and dip scatter (std of
  the angle between b and gravity over the held-back quasi-static samples, deg). The targets use the dip scatter as
  the "heading error" where an accelerometer exists, else the field scatter as an angle (100 % = 1 rad).
* attached-magnet trials (33, 35): the magnet phase is found from the data (trials.json does not give it): the
  span of 1-s windows whose median |m| differs from the first 10 s (at rest, no magnet) by more than
  MAGNET_DEVIATION_UT; the 60/40 protocol is repeated inside it.

Targets (per recording): (a) auto calibrates wherever the plain ellipsoid's heading RMS < 5 deg; (b) auto's heading
RMS <= min(as logged, full, plain ellipsoid[, 2-D ellipse]) + 0.2 deg (magnet phase: <= 1.2x); (c) realised <= 2x
predicted on >= 80 % of the recordings with truth where auto calibrates, never > 5x.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from compasscal import read_recording, run_calibration  # noqa: E402
from compasscal.atomic import write_text_atomic  # noqa: E402
from compasscal.axes import remap  # noqa: E402
from compasscal.calibration import Calibration  # noqa: E402
from compasscal.errors import CompassCalError  # noqa: E402
from compasscal.heading import heading_from_rotation, tilt_compensated_heading  # noqa: E402
from compasscal.estimators.timing import kinematic_lag_s  # noqa: E402
from compasscal.pipeline.attitudes import YAW_ONLY_TILT_ROTATION_SHARE, horizontal_rotation_share  # noqa: E402
from compasscal.preprocess import quasi_static_mask  # noqa: E402

from realdata import (  # noqa: E402
    REAL, binned_means, body_to_ned, dip_deg, fit_ellipsoid_algebraic, horizontal_calibration,
    remove_offset, static_level, stats, yaw_pitch_tilt,
)

FIT_FRACTION = 0.6
GIMBAL_EXCLUDE_DEG = 88.0
SYSTEMATIC_BIN_S = 1.0
#: the magnet phase: 1-s windows whose median |m| is this far from the magnet-free rest at the start
MAGNET_DEVIATION_UT = 2.5
MAGNET_REST_S = 10.0
#: targets of issue 12
PLAIN_OK_DEG = 5.0
TOLERANCE_DEG = 0.2
MAGNET_FACTOR = 1.2
RATIO_OK, RATIO_SHARE, RATIO_NEVER = 2.0, 0.8, 5.0
#: car: VN-100 on a car; site assumed (not in the log, see eval_vn100_heading.py) for the 2-D ellipse's H and Z
CAR_SITE = {"lat_deg": 42.339, "lon_deg": -71.089, "alt_km": 0.01, "date": "2024-03-01", "model": "igrf14"}
CAR_TURN_START_DEG = 45.0
METHODS = ("auto", "full", "as logged", "plain ellipsoid", "2-D ellipse")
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
                          {"yaw": ref["yaw_deg"][score_rows], "pitch": pitch, "roll": roll,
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


# ---------------------------------------------------------------------------------------------------- methods
def identity(rec) -> Calibration:
    return Calibration(offset=np.zeros(3), matrix=np.eye(3), units=rec.units, model="identity",
                       field_strength=float(np.median(np.linalg.norm(rec.mag, axis=1))))


def calibrations(case: Case) -> dict[str, Calibration | str]:
    """Each method's calibration on the fitting part, or its refusal ("Refused: reason")."""
    out: dict[str, Calibration | str] = {}
    for name, kw in (("auto", {}), ("full", {"model": "full"})):
        try:
            out[name] = run_calibration(case.fit, **kw).calibration
        except CompassCalError as exc:
            out[name] = f"{type(exc).__name__}: {exc}"
    out["as logged"] = identity(case.fit)
    try:
        out["plain ellipsoid"] = fit_ellipsoid_algebraic(case.fit.mag, case.fit.units)
    except (ValueError, np.linalg.LinAlgError) as exc:
        out["plain ellipsoid"] = f"failed: {exc}"
    if case.kind == "car":
        from compasscal.geomag import field as geo_field
        s = CAR_SITE
        g = geo_field(s["lat_deg"], s["lon_deg"], s["alt_km"], s["date"], model=s["model"])
        try:
            out["2-D ellipse"] = horizontal_calibration(case.fit, float(g.horizontal_nT) * 1e-5,
                                                        float(g.down_nT) * 1e-5, case.truth["pitch"],
                                                        case.truth["roll"])[0]
        except RuntimeError as exc:
            out["2-D ellipse"] = f"failed: {exc}"
    return out


def predicted_deg(cal: Calibration) -> float:
    pred = (cal.quality or {}).get("predicted_heading_error_deg") or {}
    values = [pred.get(k) for k in ("level", "tilt30")]
    values = [v for v in values if v is not None and np.isfinite(v)]
    return max(values) if values else float("nan")


def score(case: Case, cal: Calibration, lag_s: float | None = None) -> dict:
    """Held-back scores of one calibration on one case; ``lag_s``: the magnetometer's lag to compensate in scoring
    (default: only the lag a calibration says it measured, ``quality["mag_lag_s"]``)."""
    mag = case.score.mag
    lag = (cal.quality or {}).get("mag_lag_s", lag_s)
    if lag:  # a calibration that measured the magnetometer's lag: heading from the field at the attitude's instant
        t = case.score.t_s
        mag = np.column_stack([np.interp(t - lag, t, mag[:, i]) for i in range(3)])
    b = cal.apply(mag)
    if case.kind == "scatter":
        norm = np.linalg.norm(b, axis=1)
        out = {"scatter_pct": float(100 * np.std(norm) / np.mean(norm)), "dip_std": float("nan")}
        if case.score.accel_mps2 is not None:
            static = quasi_static_mask(case.score)
            if static.sum() >= 3:
                out["dip_std"] = float(np.std(dip_deg(b[static], case.score.accel_mps2[static])))
        out["rms"] = out["dip_std"] if np.isfinite(out["dip_std"]) else math.degrees(out["scatter_pct"] / 100)
        return out
    if case.kind == "optical":
        h = heading_from_rotation(b, case.truth["R"]).heading_deg
    else:
        h = tilt_compensated_heading(b, case.truth["pitch"], case.truth["roll"]).heading_deg
    v = case.truth["valid"] & np.isfinite(h)
    r = np.full(h.shape, np.nan)
    r[v], offset = remove_offset(h[v] - case.truth["yaw"][v])
    s = stats(r)
    systematic = binned_means(case.score.t_s, r, SYSTEMATIC_BIN_S)
    return {"rms": s["rms"], "p95": s["p95"], "offset": offset, "n": s["n"],
            "realised": float(np.sqrt(np.mean(systematic ** 2))) if systematic.size else float("nan")}


# ---------------------------------------------------------------------------------------------------- targets
def evaluate(case: Case, compensate_lag: bool = False) -> dict:
    """Every method's calibration and scores on one case, and the targets. ``compensate_lag``: score every method
    with the magnetometer resampled by the lag measured on the fitting part (a property of the recording, not of a
    calibration), so that the comparison isolates the calibrations."""
    cals = calibrations(case)
    res = {"case": case, "cals": cals, "scores": {}, "lag_ms": float("nan")}
    if case.fit.gyro_rad_s is not None and case.fit.t_s is not None:
        ref = next((cals[m] for m in ("auto", "plain ellipsoid", "2-D ellipse", "as logged")
                    if isinstance(cals.get(m), Calibration)), None)
        res["lag_ms"] = 1e3 * kinematic_lag_s(ref.apply(case.fit.mag), case.fit.gyro_rad_s, case.fit.t_s)
    lag_s = 1e-3 * res["lag_ms"] if compensate_lag and np.isfinite(res["lag_ms"]) else None
    for name, cal in cals.items():
        if isinstance(cal, Calibration):
            res["scores"][name] = score(case, cal, lag_s)
    sc = res["scores"]
    auto = cals["auto"]
    plain = sc.get("plain ellipsoid", {}).get("rms", np.inf)
    res["a"] = isinstance(auto, Calibration) or not plain < PLAIN_OK_DEG
    base = [sc[m]["rms"] for m in METHODS[1:] if m in sc and np.isfinite(sc[m]["rms"])]
    best = min(base) if base else np.nan
    res["best_baseline"] = best
    if isinstance(auto, Calibration):
        limit = MAGNET_FACTOR * best if case.magnet_phase else best + TOLERANCE_DEG
        res["b"] = bool(sc["auto"]["rms"] <= limit)
        pred = predicted_deg(auto)
        res["pred"] = pred
        res["ratio"] = sc["auto"].get("realised", np.nan) / pred if pred > 0 else np.nan
    else:
        res["b"], res["pred"], res["ratio"] = None, np.nan, np.nan
    return res


def fmt(x, p: int = 2) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.{p}f}"


def flag(v) -> str:
    return "n/a" if v is None else ("pass" if v else "**FAIL**")


def short_reason(text: str) -> str:
    t = text.split(": ", 1)[-1]
    for key, label in (("yaw-only", "yaw-only"), ("cannot represent", "misfit"), ("too poorly", "pred. error"),
                       ("near-singular", "near-singular"), ("implausible field", "field strength"),
                       ("usable samples", "too few samples"), ("coverage", "coverage")):
        if key in t:
            return f"refused ({label})"
    return "refused"


def render(results: list[dict], elapsed: float, quick: bool, compensate_lag: bool = False) -> str:
    flags = (" --quick" if quick else "") + (" --compensate-lag" if compensate_lag else "")
    L = ["# Real-data benchmark (issue 12)\n",
         f"Generated by `python benchmarks/real/bench_real.py{flags}` in {elapsed:.0f} s; "
         + ("every method scored with the magnetometer's measured lag removed; " if compensate_lag else "")
         + "protocol and definitions in the script's docstring. Fit on the first 60 %, scored on the last 40 %. "
         "Heading RMS / p95 per sample and *realised* (RMS of 1-s means) in degrees, offset to the reference removed "
         "per method; full-sphere sets: held-back dip-angle std (deg) / field scatter (%).\n",
         "| recording | auto | auto RMS | p95 | realised | predicted | ratio | full RMS | as logged | plain ellipsoid "
         "| 2-D ellipse | (a) | (b) | (c) |",
         "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---|"]
    for r in results:
        c, sc, cals = r["case"], r["scores"], r["cals"]

        def cell(m):
            if m not in cals:
                return ""
            if m not in sc:
                return short_reason(cals[m]) if "Refused" in cals[m] or "Error" in cals[m] else "failed"
            s = sc[m]
            if c.kind == "scatter":
                return f"{fmt(s['dip_std'])} / {fmt(s['scatter_pct'])} %"
            return fmt(s["rms"])
        auto = cals["auto"]
        a_desc = auto.model if isinstance(auto, Calibration) else short_reason(auto)
        s = sc.get("auto", {})
        ratio_ok = None if not np.isfinite(r["ratio"]) or c.kind == "scatter" else r["ratio"] <= RATIO_OK
        L.append(f"| {c.name} | {a_desc} | {cell('auto') if 'auto' in sc else '-'} | {fmt(s.get('p95'))} | "
                 f"{fmt(s.get('realised'))} | {fmt(r['pred'])} | {fmt(r['ratio'], 1)} | {cell('full')} | "
                 f"{cell('as logged')} | {cell('plain ellipsoid')} | {cell('2-D ellipse')} | {flag(r['a'])} | "
                 f"{flag(r['b'])} | {flag(ratio_ok)} |")
    ratios = [r["ratio"] for r in results if r["case"].kind != "scatter" and np.isfinite(r["ratio"])]
    n_ok = sum(x <= RATIO_OK for x in ratios)
    L.append("")
    L.append(f"Target (a) met on {sum(bool(r['a']) for r in results)} of {len(results)}; (b) met on "
             f"{sum(r['b'] is True for r in results)} of {sum(r['b'] is not None for r in results)} where auto "
             f"calibrates; (c) realised <= {RATIO_OK:g}x predicted on {n_ok} of {len(ratios)} "
             f"({100 * n_ok / max(len(ratios), 1):.0f} %, target >= {100 * RATIO_SHARE:.0f} %), above "
             f"{RATIO_NEVER:g}x on {sum(x > RATIO_NEVER for x in ratios)} (target 0).\n")
    L.append("## Refusals and notes\n")
    for r in results:
        c = r["case"]
        for m, cal in r["cals"].items():
            if isinstance(cal, str):
                L.append(f"- {c.name}, {m}: {cal}")
        auto = r["cals"]["auto"]
        if isinstance(auto, Calibration):
            rc = (auto.quality or {}).get("rotation_check", {}).get("holdout", {})
            extra = (f"; rotation check: {rc.get('rotation_deg', float('nan')):.2f} deg on 70 %, dip std "
                     f"{rc.get('dip_std_with_rotation_deg', float('nan')):.3f} with vs "
                     f"{rc.get('dip_std_without_rotation_deg', float('nan')):.3f} deg without") if rc else ""
            rot = auto.quality.get("rotation_deg")
            L.append(f"- {c.name}, auto = {auto.model}" + (f" (rotation {rot:.2f} deg)" if rot is not None else "")
                     + extra + (f"; {c.note}" if c.note else ""))
        elif c.note:
            L.append(f"- {c.name}: {c.note}")
        fit = c.fit
        if fit.gyro_rad_s is not None and fit.accel_mps2 is not None:
            share = horizontal_rotation_share(fit.accel_mps2, fit.gyro_rad_s)
            L.append(f"- {c.name}: the gyro says {100 * share:.0f} % of the rotation is about horizontal axes "
                     f"(yaw-only below {100 * YAW_ONLY_TILT_ROTATION_SHARE:.0f} %)")
        if np.isfinite(r["lag_ms"]):
            L.append(f"- {c.name}: the magnetometer {'lags' if r['lag_ms'] < 0 else 'leads'} the gyro by "
                     f"{abs(r['lag_ms']):.1f} ms (`compasscal.estimators.timing.kinematic_lag_s`, d b/dt = -omega x b on the fitting part)")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help=f"only {', '.join(QUICK)}")
    ap.add_argument("--write", default=str(Path(__file__).resolve().parent / "results.md"),
                    help="Markdown output (default benchmarks/real/results.md)")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--compensate-lag", action="store_true",
                    help="score every method with the magnetometer's measured lag behind the gyro removed")
    args = ap.parse_args(argv)
    if not REAL.is_dir():
        print(f"the shared recordings are not at {REAL.resolve()} (../shared/data relative to the repository)",
              file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    log("loading recordings ...")
    cases = load_cases(args.quick)
    results = []
    for k, case in enumerate(cases, 1):
        t1 = time.perf_counter()
        results.append(evaluate(case, compensate_lag=args.compensate_lag))
        log(f"[{k}/{len(cases)}] {case.name}: {time.perf_counter() - t1:.1f} s")
    text = render(results, time.perf_counter() - t0, args.quick, args.compensate_lag)
    print(text)
    if not args.no_write:
        write_text_atomic(args.write, text)
        log(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
