"""End-to-end pipeline benchmark: wall time of ``run_calibration`` (auto, with accelerometer), CSV reading and the report.

    .venv/bin/python benchmarks/bench_pipeline.py [--quick] [--reps R]

Scenarios (50 uT field, dip 60 deg, noise 0.3 uT, simulator defaults, 1.5 deg mag-accel misalignment): full sphere and
tilt-limited (pitch and roll each <= 20 deg, <= 28 from level). For N = 1e3, 1e4, 1e5, 1e6: median wall time of
``run_calibration`` (which fits full-accel, full, axis, sphere and, when full-accel and full are both usable, refits
both on 70 % of the data for the held-back rotation check) with the per-model fit times taken from the fits' own
``info["time_s"]``. Also: ``read_csv`` of a 1e6-row x 10 column CSV (written by ``compasscal.io.csv.write_table``) and
``write_calibration_report`` for the 1e6 sphere run. Prints a table and writes benchmarks/results_pipeline.md.
``--quick``: one repetition, 1e6 sphere only.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from compasscal.pipeline import run_calibration  # noqa: E402
from compasscal.io.csv import read_csv, write_table  # noqa: E402
from compasscal.simulation import simulate  # noqa: E402

NS = (1000, 10000, 100000, 1000000)
SCENARIOS = (("sphere", "full sphere"), ("tilt", "pitch and roll each <= 20 deg (<= 28 from level)"))


def _sim(motion: str, n: int, seed: int = 0):
    return simulate(n, motion=motion, max_tilt_deg=20, noise_std=0.3, misalignment_deg=1.5, seed=seed)


def bench_calibration(motion: str, n: int, reps: int) -> dict:
    rec = _sim(motion, n).recording
    times, run = [], None
    for _ in range(reps):
        t0 = time.perf_counter()
        run = run_calibration(rec)
        times.append(time.perf_counter() - t0)
    fits = {name: float(f.info.get("time_s", float("nan"))) for name, f in run.candidates.items()}
    hold = run.calibration.quality.get("rotation_check", {}).get("holdout")
    return {"t": float(np.median(times)), "t_min": float(np.min(times)), "model": run.calibration.model,
            "fits": fits, "holdout": hold is not None, "run": run}


def bench_csv(n: int, reps: int) -> tuple[float, float]:
    r = _sim("sphere", n).recording
    cols = {"t": r.t_s, "mx": r.mag[:, 0], "my": r.mag[:, 1], "mz": r.mag[:, 2], "ax": r.accel_mps2[:, 0],
            "ay": r.accel_mps2[:, 1], "az": r.accel_mps2[:, 2], "gx": r.gyro_rad_s[:, 0], "gy": r.gyro_rad_s[:, 1],
            "gz": r.gyro_rad_s[:, 2]}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rec.csv"
        write_table(path, cols)
        size = path.stat().st_size / 1e6
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            rec = read_csv(path)
            times.append(time.perf_counter() - t0)
        assert rec.mag.shape == (n, 3) and rec.accel_mps2 is not None and rec.gyro_rad_s is not None
    return float(np.median(times)), size


def bench_report(run) -> float:
    from compasscal.report import write_calibration_report

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_calibration_report(run, tmp)
        return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one repetition; 1e6 only for the sphere")
    ap.add_argument("--reps", type=int, default=3, help="repetitions per point (median; 1e6: at most 2)")
    args = ap.parse_args(argv)
    reps = 1 if args.quick else args.reps
    env = (f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}, "
           f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start")
    print(env, flush=True)
    rows = []
    run_1e6 = None
    for motion, label in SCENARIOS:
        for n in NS:
            if args.quick and n == 1000000 and motion != "sphere":
                continue
            r = bench_calibration(motion, n, min(reps, 2) if n >= 1000000 else reps)
            if motion == "sphere" and n == 1000000:
                run_1e6 = r["run"]
            fits = ", ".join(f"{k} {1e3 * v:.0f}" for k, v in r["fits"].items())
            rows.append((label, n, r))
            print(f"{label:>20} N={n:>8}  run_calibration {r['t']:8.3f} s (min {r['t_min']:.3f})  chosen "
                  f"{r['model']:<10} holdout {'yes' if r['holdout'] else 'no '}  fits ms: {fits}", flush=True)
    t_csv, size = bench_csv(1000000, min(reps, 3))
    print(f"read_csv 1e6 x 10 ({size:.0f} MB): {t_csv:.3f} s", flush=True)
    t_rep = bench_report(run_1e6) if run_1e6 is not None else float("nan")
    print(f"write_calibration_report (1e6 sphere run): {t_rep:.3f} s", flush=True)

    lines = ["# Pipeline benchmark", "", f"`benchmarks/bench_pipeline.py {' '.join(argv or sys.argv[1:])}`".replace(
        " `", "`") + f" - {env}", "",
             "Simulated recordings: 50 uT, dip 60 deg, noise 0.3 uT, 1.5 deg mag-accel misalignment, simulator "
             "defaults. `run_calibration` in auto mode with the accelerometer: fits full-accel, full, axis, sphere, "
             "then (when full-accel and full are both usable) the held-back rotation check, which refits full-accel "
             "and full on 70 % of the samples. Median wall time over the repetitions; per-model fit times from the "
             "fits' `info[\"time_s\"]` (last repetition).", "",
             "| scenario | N | run_calibration s | chosen | holdout | full-accel ms | full ms | axis ms | sphere ms |",
             "|---|---|---|---|---|---|---|---|---|"]
    for label, n, r in rows:
        f = r["fits"]
        cells = [f"{1e3 * f[k]:.0f}" if k in f else "-" for k in ("full-accel", "full", "axis", "sphere")]
        lines.append(f"| {label} | {n} | {r['t']:.3f} | {r['model']} | {'yes' if r['holdout'] else 'no'} | "
                     + " | ".join(cells) + " |")
    lines += ["", f"- `read_csv`, 1e6 rows x 10 columns ({size:.0f} MB, `write_table` output): {t_csv:.3f} s",
              f"- `write_calibration_report` for the 1e6-sample full-sphere run: {t_rep:.3f} s", ""]
    out = Path(__file__).resolve().parent / "results_pipeline.md"
    out.write_text("\n".join(lines) + "\n")
    print(f"\nwritten {out}")


if __name__ == "__main__":
    main()
