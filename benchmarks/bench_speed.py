"""Where users wait (issue 23): start-up, a long CSV calibrated end to end, a long flight, WMM synthesis.

    .venv/bin/python benchmarks/bench_speed.py [--rows 1000000] [--repeats 3] [--skip calibrate,flight,...]

Each figure is measured beside its baseline in the same run, and printed as a ratio with the load average, so
that a loaded machine shows as load rather than as a regression. Wall time is the best of ``--repeats``; CPU
time (user + system, of the child process where there is one) is printed beside it: on a shared machine it is
the steadier of the two.

1. ``compasscal --help`` against ``python -c "import numpy"`` (target: at most 0.15 s more).
2. ``compasscal calibrate big.csv --units uT --accel-units mps2 -o cal.json -q`` on a CSV of ``--rows`` rows
   (t, mx..az; random attitudes, 64 MB at 1e6 rows) against a ten-line pandas + SVD ellipsoid fit reading the
   same file (target: at most 1.2x). pandas is a benchmark-only dependency (pinned in requirements.lock).
3. ``compasscal flight flight.csv --date 2026-06-01 -o cal.json -q`` on the 1-hour 100 Hz flight of
   bench_flight.py (seed 7, 360,000 rows, 51 MB, the CSV ``compasscal simulate --scenario flight`` writes) against a
   pandas + least-squares fit of ``raw = D b + o + c s`` reading the same file (target: at most 3 s wall, judged
   only at load < 1).
4. WMM2025 at 2e5 random points (all field elements and rates) against NOAA's vectorised ``wmm-calculator``
   (the pinned version) (target: at least 7x as fast, wall time). Single BLAS thread for both; ours runs on the
   threads ``field`` takes by itself (2 on a 2-core machine whose other core is free, said in the row, its CPU
   ratio beside: all threads' time) and again on one (``threads=1``), printed as a second row for reference.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # one core, before numpy loads
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib.metadata  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: the pandas + SVD script of the calibrate baseline: read the magnetometer columns, fit the quadric, o and W
BASELINE_SCRIPT = '''
import sys
import numpy as np
import pandas as pd

m = pd.read_csv(sys.argv[1], usecols=["mx", "my", "mz"]).to_numpy(dtype=float)
c = m.mean(axis=0); s = m.std(); x, y, z = ((m - c) / s).T                    # centred, unit scale
D = np.column_stack([x*x, y*y, z*z, 2*x*y, 2*x*z, 2*y*z, 2*x, 2*y, 2*z, np.ones_like(x)])
v = np.linalg.svd(D, full_matrices=False)[2][-1]                              # quadric with least |D v|
A = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]]); b = v[6:9]
centre = -np.linalg.solve(A, b); k = centre @ A @ centre - v[9]
lam, vec = np.linalg.eigh(A / k); W = vec @ np.diag(np.sqrt(lam)) @ vec.T     # |W (m - o)| = 1
print("offset", centre * s + c, "W", (W / s).tolist())
'''
TARGETS = {"help_s": 0.15, "calibrate_ratio": 1.2, "flight_s": 3.0, "wmm_ratio": 7.0}


def load() -> str:
    return "/".join(f"{v:.2f}" for v in os.getloadavg())


def _run(argv: list[str], cwd: str | None = None) -> tuple[float, float]:
    """Wall and CPU seconds (user + system of the child) of one command, which must succeed."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(argv, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _best(commands: list[list[str]], repeats: int, cwd: str | None = None) -> list[tuple[float, float]]:
    """Best wall and best CPU time of each command, the commands interleaved so that load falls on all alike."""
    runs: list[list[tuple[float, float]]] = [[] for _ in commands]
    for _ in range(repeats):
        for argv, out in zip(commands, runs):
            out.append(_run(argv, cwd))
    return [(min(w for w, _ in r), min(c for _, c in r)) for r in runs]


def _compasscal() -> list[str]:
    script = Path(sys.executable).with_name("compasscal")
    return [str(script)] if script.exists() else [sys.executable, "-m", "compasscal.cli.main"]


def bench_help(repeats: int) -> dict:
    numpy, ours = _best([[sys.executable, "-c", "import numpy"], _compasscal() + ["--help"]], max(repeats, 5))
    return {"name": "compasscal --help", "ours": ours, "base": numpy, "baseline": 'python -c "import numpy"',
            "verdict": ours[0] - numpy[0] <= TARGETS["help_s"],
            "goal": f"<= +{TARGETS['help_s']:g} s (wall +{ours[0] - numpy[0]:.2f} s, CPU +{ours[1] - numpy[1]:.2f} s)"}


def write_big_csv(path: Path, rows: int, seed: int = 3) -> None:
    """t, mx..az: a distorted magnetometer (uT) and accelerometer (m/s^2) at uniformly random attitudes."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(rows, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    R_body_to_ned = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                              np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                              np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)
    field_ned_ut = np.array([20.0, 1.5, 43.0])
    gravity_sf_ned = np.array([0.0, 0.0, -9.80665])          # specific force at rest: -g along down
    D = np.array([[1.04, 0.02, -0.01], [0.02, 0.97, 0.015], [-0.01, 0.015, 1.01]])
    offset_ut = np.array([12.0, -7.5, 21.0])
    mag = np.einsum("nji,j->ni", R_body_to_ned, field_ned_ut) @ D.T + offset_ut + rng.normal(0, 0.3, (rows, 3))
    accel = np.einsum("nji,j->ni", R_body_to_ned, gravity_sf_ned) + rng.normal(0, 0.05, (rows, 3))
    table = np.column_stack([np.arange(rows) / 100.0, mag, accel])
    np.savetxt(path, table, fmt="%.5f", delimiter=",", header="t,mx,my,mz,ax,ay,az", comments="")


def bench_calibrate(rows: int, repeats: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="compasscal-bench-") as tmp:
        csv = Path(tmp) / "big.csv"
        write_big_csv(csv, rows)
        script = Path(tmp) / "baseline.py"
        script.write_text(BASELINE_SCRIPT)
        base, ours = _best([[sys.executable, str(script), str(csv)],
                            _compasscal() + ["calibrate", str(csv), "--units", "uT", "--accel-units", "mps2", "-o",
                                             str(Path(tmp) / "cal.json"), "-q"]], repeats, cwd=tmp)
        size_mb = csv.stat().st_size / 1e6
    return {"name": f"calibrate {rows:,}-row CSV ({size_mb:.0f} MB)", "ours": ours, "base": base,
            "baseline": "pandas + SVD ellipsoid", "verdict": ours[0] / base[0] <= TARGETS["calibrate_ratio"],
            "goal": f"<= {TARGETS['calibrate_ratio']:g}x"}


def _timed(fn, repeats: int) -> tuple[float, float]:
    walls, cpus = [], []
    for _ in range(repeats):
        start, cpu = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - start)
        cpus.append(time.process_time() - cpu)
    return min(walls), min(cpus)


#: the flight baseline: pandas reads the same CSV, the simulation's model field (from its truth file) rotated into
#: the body by the logged quaternions, one least-squares fit of raw = D b + o + c s
FLIGHT_BASELINE_SCRIPT = '''
import json, sys
import numpy as np
import pandas as pd

d = pd.read_csv(sys.argv[1], usecols=["mx_uT", "my_uT", "mz_uT", "qw", "qx", "qy", "qz", "current_a"])
f = np.array(json.load(open(sys.argv[2]))["field_ned_uT"])
q = d[["qw", "qx", "qy", "qz"]].to_numpy(); w, u = q[:, :1], -q[:, 1:]       # R_body_to_ned^T
c = 2 * np.cross(u, f); body = f + w * c + np.cross(u, c)                     # the expected body field
A = np.column_stack([body, np.ones(len(d)), d["current_a"].to_numpy()])
print(np.linalg.lstsq(A, d[["mx_uT", "my_uT", "mz_uT"]].to_numpy(), rcond=None)[0])
'''


def bench_flight(repeats: int) -> dict:
    """``compasscal flight`` end to end (a subprocess: start-up, imports, the CSV read, the fit, the file) on the
    1-hour 100 Hz flight of bench_flight.py (seed 7) written once as the flight CSV ``compasscal simulate
    --scenario flight`` writes (the headline format; no DataFlash .bin row: the package has no .bin writer), against
    a pandas + least-squares script on the same file, interleaved, ``repeats`` runs each. Judged only at load < 1
    (the 1-minute load average before and after the runs): under load the row says "not judged"."""
    from compasscal.simulation.flight import write_flight_csv

    with tempfile.TemporaryDirectory(prefix="compasscal-bench-") as tmp:
        csv, truth = write_flight_csv(Path(tmp) / "flight.csv", seed=7, duration_s=3600.0, rate_hz=100.0)
        rows = sum(1 for _ in open(csv)) - 1
        script = Path(tmp) / "baseline.py"
        script.write_text(FLIGHT_BASELINE_SCRIPT)
        before = os.getloadavg()[0]
        base, ours = _best([[sys.executable, str(script), str(csv), str(truth)],
                            _compasscal() + ["flight", str(csv), "--date", "2026-06-01", "-o",
                                             str(Path(tmp) / "cal.json"), "-q"]], repeats, cwd=tmp)
        size_mb = csv.stat().st_size / 1e6
    busiest = max(before, os.getloadavg()[0])
    verdict: bool | str = ours[0] <= TARGETS["flight_s"] if busiest < 1 else f"not judged: load {busiest:.2f}"
    return {"name": f"flight, 1 h at 100 Hz, {rows:,}-row CSV ({size_mb:.0f} MB), end to end", "ours": ours,
            "base": base, "baseline": "pandas + least squares", "verdict": verdict,
            "goal": f"<= {TARGETS['flight_s']:g} s (wall) at load < 1"}


def bench_wmm(points: int, repeats: int) -> list[dict]:
    """Ours on the threads ``field`` takes by itself (``compasscal.geomag.parallel``: 2 on this machine when the
    other core is free, else 1; the row says which) and on one (``threads=1``), and ``wmm-calculator`` (numpy,
    one thread), interleaved. The verdict is on the wall time
    of the first (what a user waits for); the CPU ratio beside it counts every thread's time."""
    from wmm import wmm_calc

    from compasscal.geomag import field
    from compasscal.geomag.parallel import thread_count

    rng = np.random.default_rng(1)
    lat = np.degrees(np.arcsin(rng.uniform(-1.0, 1.0, points)))
    lon, alt, year = rng.uniform(-180.0, 180.0, points), rng.uniform(0.0, 10.0, points), rng.uniform(2025, 2030, points)

    def noaa():
        model = wmm_calc()
        model.setup_time(dyear=year)
        model.setup_env(lat, lon, alt, unit="km", msl=False)
        return model.get_all()

    used: list[int] = []

    def ours():
        used.append(thread_count(points))     # field()'s own choice (a second thread only on a free core), made
        return field(lat, lon, alt, year, threads=used[-1])   # here to be reported; timed with the call

    runs = {"ours": ours, "serial": lambda: field(lat, lon, alt, year, threads=1), "base": noaa}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # wmm-calculator warns about every point in the polar blackout zones
        for run in runs.values():
            run()                                                             # parse and cache the coefficients
        used.clear()
        timings: dict[str, list[tuple[float, float]]] = {name: [] for name in runs}
        for _ in range(max(repeats, 5)):
            for name, run in runs.items():
                timings[name].append(_timed(run, 1))
        best = {name: (min(w for w, _ in t), min(c for _, c in t)) for name, t in timings.items()}
    most = max(used)
    threads = (f"{most} thread{'s' if most > 1 else ''}" + ("" if min(used) == most else
               f" in {used.count(most)} of {len(used)} runs (1 without a free core)"))
    baseline = f"wmm-calculator {importlib.metadata.version('wmm-calculator')} (1 thread)"
    common = {"base": best["base"], "baseline": baseline, "inverse": True}
    return [{"name": f"WMM2025, {points:,} points, {threads}", "ours": best["ours"],
             "verdict": best["base"][0] / best["ours"][0] >= TARGETS["wmm_ratio"],
             "goal": f">= {TARGETS['wmm_ratio']:g}x faster (wall)", **common},
            {"name": f"WMM2025, {points:,} points, 1 thread (threads=1)", "ours": best["serial"], "verdict": None,
             "goal": "for reference", **common}]


def _met(verdict: bool | str | None) -> str:
    return "-" if verdict is None else verdict if isinstance(verdict, str) else "yes" if verdict else "NO"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000, help="rows of the calibrate CSV")
    ap.add_argument("--points", type=int, default=200_000, help="WMM points")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each command (best is kept)")
    ap.add_argument("--skip", default="", help="comma-separated: help,calibrate,flight,wmm")
    args = ap.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    # byte-compile the package first, as `pip install` does: an editable checkout under PYTHONDONTWRITEBYTECODE
    # would otherwise compile every module again on each run (0.2 s of CPU no installed user pays)
    import compileall
    import compasscal
    compileall.compile_dir(str(Path(compasscal.__file__).parent), quiet=1)
    start_load = load()
    rows = []
    for name, bench in (("help", lambda: bench_help(args.repeats)),
                        ("calibrate", lambda: bench_calibrate(args.rows, args.repeats)),
                        ("flight", lambda: bench_flight(args.repeats)),
                        ("wmm", lambda: bench_wmm(args.points, args.repeats))):
        if name not in skip:
            made = bench()
            for row in made if isinstance(made, list) else [made]:
                row["load"] = load()
                rows.append(row)
                print(f"{row['name']}: done (load {row['load']})", file=sys.stderr)
    print(f"bench_speed: {os.cpu_count()} CPUs, numpy {np.__version__}, load average (1/5/15 min) at start "
          f"{start_load}, at end {load()}")
    print("| what | compasscal wall / CPU (s) | baseline | baseline wall / CPU (s) | ratio wall / CPU | target | "
          "met | load after |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        (ow, oc), (bw, bc) = r["ours"], r["base"]
        ratio = (f"{bw / ow:.2f}x / {bc / oc:.2f}x faster" if r.get("inverse") else
                 f"{ow / bw:.2f}x / {oc / bc:.2f}x")
        print(f"| {r['name']} | {ow:.2f} / {oc:.2f} | {r['baseline']} | {bw:.2f} / {bc:.2f} | {ratio} | {r['goal']} "
              f"| {_met(r['verdict'])} | {r['load']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
