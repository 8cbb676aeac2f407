"""Estimator benchmark: wall time, hard-iron RMSE against the Cramér-Rao bound, worst heading error.

    .venv/bin/python benchmarks/bench_estimators.py [--quick]

50 uT field, dip 60 deg, noise 0.3 uT, simulator defaults (|hard iron| 50 uT, +-5 % soft iron, 2 deg
non-orthogonality); scenarios: full sphere, full sphere with 1.5 deg mag-accel misalignment, tilt-limited (pitch and
roll each <= 20 deg, <= 28 from level) with 1.5 deg misalignment. Bounds: the magnetometer-only (full ellipsoid, F
fixed) bound beside the mag-only fits, the joint (with accelerometer) bound beside full-accel. Heading: worst error
over 360 deg of yaw (1 deg steps) at 0 deg tilt and at 30 deg tilt (8 tilt directions), tilt-compensated with the
known pitch/roll, noise-free readings through the fitted calibration, averaged over seeds; for mag-only fits both raw
(W used as if in the accelerometer frame) and after the best rotation (Procrustes against the truth). Prints a table
with PASS/FAIL against the issue's targets and writes benchmarks/results_estimators.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from compasscal.estimators import crlb  # noqa: E402
from compasscal.estimators import axis, full, full_accel, sphere  # noqa: E402
from compasscal.simulation import field_ned, simulate  # noqa: E402
from compasscal.geometry.rotations import R_body_to_ned_from_euler  # noqa: E402

ESTIMATORS = (sphere, axis, full, full_accel)
SCENARIOS = (("sphere", 0.0), ("sphere", 1.5), ("tilt", 1.5))


def heading_deg(b, pitch, roll):
    """Tilt-compensated heading (paper eq. (3), corrected), FRD body, NED."""
    hx, hy, hz = b[..., 0], b[..., 1], b[..., 2]
    return np.degrees(np.arctan2(hz * np.sin(roll) - hy * np.cos(roll),
                                 hx * np.cos(pitch) + hy * np.sin(pitch) * np.sin(roll)
                                 + hz * np.sin(pitch) * np.cos(roll)))


def worst_heading_error(o_fit, W_fit, o_true, W_true, tilt_deg, dip_deg=60.0):
    yaw = np.radians(np.arange(360.0))
    if tilt_deg == 0:
        pr = [(0.0, 0.0)]
    else:
        t = np.radians(tilt_deg)
        pr = [(t * np.cos(a), t * np.sin(a)) for a in np.radians(np.arange(0, 360, 45))]
    D = np.linalg.inv(W_true)
    bned = field_ned(50.0, dip_deg)
    worst = 0.0
    for pitch, roll in pr:
        R = R_body_to_ned_from_euler(yaw, np.full_like(yaw, pitch), np.full_like(yaw, roll))
        b = np.einsum("nji,j->ni", R, bned)
        m = b @ D.T + o_true
        bc = (m - o_fit) @ W_fit.T
        err = (heading_deg(bc, pitch, roll) - np.degrees(yaw) + 180.0) % 360.0 - 180.0
        worst = max(worst, float(np.max(np.abs(err))))
    return worst


def best_rotation(W_fit, W_true):
    U, _, Vt = np.linalg.svd(W_true @ W_fit.T)
    Q = U @ Vt
    if np.linalg.det(Q) < 0:
        U[:, -1] *= -1
        Q = U @ Vt
    return Q @ W_fit


def run(quick: bool):
    Ns = [1000, 10000, 100000, 1000000]
    seeds = {300: 40, 1000: 100, 10000: 20, 100000: 4, 1000000: 1} if not quick else \
        {300: 20, 1000: 30, 10000: 6, 100000: 2, 1000000: 1}
    rows = []
    for motion, mis in SCENARIOS:
        for N in ([300] if motion == "tilt" else []) + Ns:
            K = seeds[N]
            acc = {m.NAME: {"e2": [], "b2": [], "t": [], "h0": [], "h30": [], "h0a": [], "h30a": [], "warn": 0}
                   for m in ESTIMATORS}
            for seed in range(K):
                sim = simulate(N, motion=motion, max_tilt_deg=20, noise_std=0.3, misalignment_deg=mis, seed=seed)
                mag, acl = sim.recording.mag, sim.recording.accel_mps2
                bmag = crlb.hard_iron_crlb(sim, "mag")["offset_rmse_bound"]
                bjoint = crlb.hard_iron_crlb(sim, "joint")["offset_rmse_bound"]
                for mod in ESTIMATORS:
                    if mod is full_accel and N >= 1000000 and quick:
                        continue
                    t0 = time.perf_counter()
                    r = mod.fit(mag, accel=acl if mod.NEEDS_ACCEL else None, field_strength=50.0)
                    dt = time.perf_counter() - t0
                    a = acc[mod.NAME]
                    a["t"].append(dt)
                    a["e2"].append(float(np.sum((r.offset - sim.truth.offset) ** 2)))
                    a["b2"].append((bjoint if mod.NEEDS_ACCEL else bmag) ** 2)
                    a["warn"] += bool(r.warnings)
                    Wt = sim.truth.matrix
                    a["h0"].append(worst_heading_error(r.offset, r.matrix, sim.truth.offset, Wt, 0))
                    a["h30"].append(worst_heading_error(r.offset, r.matrix, sim.truth.offset, Wt, 30))
                    Wa = best_rotation(r.matrix, Wt)
                    a["h0a"].append(worst_heading_error(r.offset, Wa, sim.truth.offset, Wt, 0))
                    a["h30a"].append(worst_heading_error(r.offset, Wa, sim.truth.offset, Wt, 30))
            for mod in ESTIMATORS:
                a = acc[mod.NAME]
                if not a["t"]:
                    continue
                k = len(a["e2"])
                rmse = float(np.sqrt(np.mean(a["e2"])))
                bound = float(np.sqrt(np.mean(a["b2"])))
                # 95 % interval of the ratio from the chi^2 spread of an RMSE over k seeds (3 components each)
                lo = np.sqrt(stats.chi2.ppf(0.025, 3 * k) / (3 * k))
                hi = np.sqrt(stats.chi2.ppf(0.975, 3 * k) / (3 * k))
                rows.append({"motion": motion + ("20" if motion == "tilt" else ""), "mis": mis, "N": N, "K": k,
                             "est": mod.NAME, "t_ms": 1e3 * float(np.median(a["t"])), "rmse": rmse, "bound": bound,
                             "ratio": rmse / bound, "ratio_ci": (rmse / bound / hi, rmse / bound / lo),
                             "h0": float(np.mean(a["h0"])), "h30": float(np.mean(a["h30"])),
                             "h0a": float(np.mean(a["h0a"])), "h30a": float(np.mean(a["h30a"])),
                             "h30_p90": float(np.percentile(a["h30"], 90)), "warn": a["warn"]})
                r_ = rows[-1]
                print(f"{r_['motion']:>7} mis={mis:3.1f} N={N:>7} K={k:>3} {r_['est']:>10}  {r_['t_ms']:9.2f} ms  "
                      f"rmse {rmse:8.4f}  bound {bound:8.4f}  x{r_['ratio']:6.3f}  "
                      f"head0 {r_['h0']:7.3f}/{r_['h0a']:7.3f}  head30 {r_['h30']:7.3f}/{r_['h30a']:7.3f}", flush=True)
    return rows


def timing():
    out = {}
    for N, reps in ((10000, 30), (1000000, 5)):
        sim = simulate(N, motion="sphere", noise_std=0.3, seed=0)
        full.fit(sim.recording.mag)
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            full.fit(sim.recording.mag)
            ts.append(time.perf_counter() - t0)
        out[N] = (float(np.median(ts)), float(np.min(ts)))
    return out


def find(rows, motion, mis, N, est):
    for r in rows:
        if r["motion"] == motion and r["mis"] == mis and r["N"] == N and r["est"] == est:
            return r
    return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer seeds, skip full-accel at 1e6")
    args = ap.parse_args(argv)
    env = f"python {platform.python_version()}, numpy {np.__version__}, OPENBLAS_CORETYPE=" \
          f"{os.environ.get('OPENBLAS_CORETYPE', '(unset)')}, {platform.machine()}"
    print(env)
    rows = run(args.quick)
    tm = timing()
    checks = []
    for N in (300, 1000):
        r = find(rows, "tilt20", 1.5, N, "full-accel")
        if r:
            checks.append((f"full-accel tilt20 N={N}: hard-iron RMSE <= 1.3x bound", r["ratio"] <= 1.3,
                           f"x{r['ratio']:.3f} (95% CI of the ratio {r['ratio_ci'][0]:.2f}-{r['ratio_ci'][1]:.2f}, "
                           f"K={r['K']})"))
    for mis in (0.0, 1.5):
        r = find(rows, "sphere", mis, 1000, "full-accel")
        checks.append((f"full-accel sphere mis={mis} N=1000: hard-iron RMSE <= 1.10x bound", r["ratio"] <= 1.10,
                       f"x{r['ratio']:.3f} (95% CI {r['ratio_ci'][0]:.2f}-{r['ratio_ci'][1]:.2f}, K={r['K']})"))
        checks.append((f"full-accel sphere mis={mis} N=1000: worst heading at 30 deg tilt <= 0.12 deg",
                       max(r["h30"], r["h0"]) <= 0.12,
                       f"mean worst {r['h30']:.3f} deg (p90 {r['h30_p90']:.3f}), level {r['h0']:.3f}"))
    checks.append(("full 1e4 samples <= 10 ms", tm[10000][0] <= 0.010,
                   f"median {1e3 * tm[10000][0]:.2f} ms, min {1e3 * tm[10000][1]:.2f} ms"))
    checks.append(("full 1e6 samples <= 1 s", tm[1000000][0] <= 1.0,
                   f"median {tm[1000000][0]:.3f} s, min {tm[1000000][1]:.3f} s"))
    lines = ["# Estimator benchmark", "", f"`{' '.join(['benchmarks/bench_estimators.py'] + (argv or sys.argv[1:]))}`"
             f" - {env}", "",
             "50 uT field, dip 60 deg, noise 0.3 uT, |hard iron| 50 uT, +-5 % soft iron, 2 deg non-orthogonality. "
             "RMSE over K seeds; bound = RMS over seeds of the Cramér-Rao bound (mag-only model for sphere/axis/full, "
             "joint model for full-accel). Heading: mean over seeds of the worst error over 360 deg yaw, "
             "raw / after best rotation, at 0 and 30 deg tilt. `warn`: seeds whose fit carried a warning.", "",
             "| motion | mis deg | N | K | estimator | time ms | RMSE uT | bound uT | ratio | head 0 raw/aligned | "
             "head 30 raw/aligned | warn |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['motion']} | {r['mis']} | {r['N']} | {r['K']} | {r['est']} | {r['t_ms']:.2f} | "
                     f"{r['rmse']:.4f} | {r['bound']:.4f} | {r['ratio']:.3f} | {r['h0']:.3f} / {r['h0a']:.3f} | "
                     f"{r['h30']:.3f} / {r['h30a']:.3f} | {r['warn']} |")
    lines += ["", "## Targets", ""]
    for name, ok, detail in checks:
        lines.append(f"- **{'PASS' if ok else 'FAIL'}** {name}: {detail}")
    text = "\n".join(lines) + "\n"
    print()
    print("\n".join(lines[lines.index("## Targets"):]))
    out = Path(__file__).resolve().parent / "results_estimators.md"
    out.write_text(text)
    print(f"\nwritten {out}")


if __name__ == "__main__":
    main()
