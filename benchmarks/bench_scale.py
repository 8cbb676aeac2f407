"""Scale benchmark: ``compasscal calibrate`` and ``compasscal apply`` on one very long CSV, on one core.

    .venv/bin/python benchmarks/bench_scale.py [--rows 10000000] [--keep DIR]

Writes a simulated recording of ``--rows`` rows (default 1e7, about 1.55 GB) into a temporary folder, with the
columns ``compasscal simulate`` writes (t, mx_uT..mz_uT, ax..az, gx..gz, yaw_deg, 12 significant digits): one sensor
(the offset and soft iron of seed 0), turned through the whole sphere again in every block of 1e6 rows with fresh
noise. Then runs ``compasscal calibrate`` and ``compasscal apply`` on it, each as its own process pinned to one
CPU (sched_setaffinity, one BLAS/OpenMP thread), and prints wall time and peak memory (the child's
``ru_maxrss``, read by a small wrapper process that runs nothing else) against the targets: calibrate <= 30 s,
apply <= 20 s, <= 1 GiB each. ``--keep DIR`` writes the CSV there and keeps it (and reuses it when present).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from compasscal.io.csv_stream import CsvBlockWriter  # noqa: E402
from compasscal.simulation import simulate  # noqa: E402

TARGETS = {"calibrate": (30.0, 1024.0), "apply": (20.0, 1024.0)}
BLOCK_ROWS = 1_000_000
COLUMNS = ["t", "mx_uT", "my_uT", "mz_uT", "ax", "ay", "az", "gx", "gy", "gz", "yaw_deg"]

#: runs argv[1:] pinned to one CPU and prints the child's peak RSS (KiB) as the last line of stderr
_WRAPPER = """
import os, resource, subprocess, sys
os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
rc = subprocess.run(sys.argv[1:]).returncode
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr)
sys.exit(rc)
"""


def write_recording(path: Path, rows: int) -> None:
    """``rows`` rows of one simulated sensor, written block by block (memory: one block)."""
    first = simulate(10, seed=0)
    offset, distortion = first.truth.offset, first.truth.distortion
    with open(path, "w", encoding="ascii", newline="") as handle:
        writer = CsvBlockWriter(handle, COLUMNS, precision=12)
        t0 = 0.0
        for k, start in enumerate(range(0, rows, BLOCK_ROWS)):
            n = min(BLOCK_ROWS, rows - start)
            rec = simulate(n, offset=offset, distortion=distortion, seed=k + 1, duration_s=120.0 * n / BLOCK_ROWS,
                           misalignment_deg=1.5).recording
            t = rec.t_s + t0
            t0 = t[-1] + (t[1] - t[0] if n > 1 else 1e-3)
            values = [t, *rec.mag.T, *rec.accel_mps2.T, *rec.gyro_rad_s.T, rec.reference_heading_deg]
            writer.write(dict(zip(COLUMNS, values)))


def timed(argv: list[str]) -> tuple[float, float, str]:
    """(wall s, peak MiB, stdout) of one command on one CPU."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", _WRAPPER, *argv], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    peak_kib = float(done.stderr.strip().splitlines()[-1])
    return wall, peak_kib / 1024.0, done.stdout


def honesty(rows: int = 1_000_000, caps=(100_000, 10_000)) -> None:
    """Is a thinned fit honest? The full-data fit of a ``rows``-row simulation against fits of the same recording
    thinned to each cap (``thin_recording``): the largest parameter difference in the thinned fit's own standard
    deviations (honest: ~1-3), and both predicted heading errors (the thinned one should be larger, by about
    sqrt(rows / kept) in its parameters' part)."""
    from compasscal.io.csv_stream import thin_recording
    from compasscal.pipeline import run_calibration

    rec = simulate(rows, seed=3, misalignment_deg=1.5).recording
    fits = {rows: (rows, run_calibration(rec).calibration)}
    for cap in caps:
        thin = thin_recording(rec, cap)
        fits[cap] = (len(thin), run_calibration(thin).calibration)
    full = fits[rows][1]
    p_full = np.concatenate([full.offset, full.matrix.ravel()])
    print(f"thinning honesty on a {rows}-row simulation (the full-data fit as reference):")
    print("| rows fitted | model | max abs(p - p_full) / sigma | predicted deg at 30 deg tilt (parameters part) |")
    print("|---|---|---|---|")
    for kept, cal in fits.values():
        p = np.concatenate([cal.offset, cal.matrix.ravel()])
        z = np.max(np.abs(p - p_full) / np.sqrt(np.diag(cal.covariance)))
        pred = cal.quality["predicted_heading_error_deg"]
        print(f"| {kept} | {cal.model} | {z:.2f} | {pred['tilt30']:.4f} ({pred['tilt30_from_parameters']:.4f}) |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=float, default=1e7, help="rows of the CSV (default 1e7)")
    parser.add_argument("--keep", metavar="DIR", help="write the CSV into DIR and keep it (reused when present)")
    parser.add_argument("--honesty", action="store_true",
                        help="instead: compare thinned fits with the full-data fit of a 1e6-row simulation")
    args = parser.parse_args()
    if args.honesty:
        honesty()
        return 0
    rows = int(args.rows)
    tool = str(Path(sys.executable).with_name("compasscal"))
    with tempfile.TemporaryDirectory(prefix="compasscal-scale-") as tmp:
        folder = Path(args.keep) if args.keep else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        csv_path = folder / f"scale_{rows}.csv"
        if not csv_path.exists():
            start = time.perf_counter()
            write_recording(csv_path, rows)
            print(f"wrote {csv_path} ({rows} rows) in {time.perf_counter() - start:.0f} s", file=sys.stderr)
        size_mb = csv_path.stat().st_size / 1e6
        cal_path, out_path = Path(tmp) / "cal.json", Path(tmp) / "calibrated.csv"
        results = {}
        results["calibrate"] = timed([tool, "calibrate", str(csv_path), "-o", str(cal_path)])
        results["apply"] = timed([tool, "apply", str(cal_path), str(csv_path), "-o", str(out_path)])
        cal = json.loads(cal_path.read_text())
    quality = cal.get("quality", {})
    load = os.getloadavg()
    print(f"{rows} rows, {size_mb:.0f} MB CSV; Python {platform.python_version()}, one CPU per command, load "
          f"average {load[0]:.1f} (the machine is shared: timings are under that load)")
    print(f"| {'command':9} | {'wall s':>7} | {'target s':>8} | {'peak MiB':>8} | {'target MiB':>10} | ok |")
    print(f"|{'-' * 11}|{'-' * 9}|{'-' * 10}|{'-' * 10}|{'-' * 12}|----|")
    for name, (wall, peak, _) in results.items():
        t_max, m_max = TARGETS[name]
        ok = "yes" if wall <= t_max and peak <= m_max else "NO"
        print(f"| {name:9} | {wall:7.1f} | {t_max:8.0f} | {peak:8.0f} | {m_max:10.0f} | {ok:2} |")
    predicted = quality.get("predicted_heading_error_deg", {})
    print(f"calibrate fitted {quality.get('n_input_samples')} of {quality.get('n_rows_read', rows)} rows: model "
          f"{cal.get('model')}, predicted heading error {json.dumps(predicted)[:160]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
