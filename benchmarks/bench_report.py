"""Benchmark-ish check (not collected by pytest): the calibration report for 1e6 samples in <= 10 s.

    .venv/bin/python benchmarks/bench_report.py [n_samples]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from compasscal.pipeline import run_calibration
from compasscal.report import write_calibration_report
from compasscal.simulation import simulate

LIMIT_S = 10.0


def main(n: int = 1_000_000) -> int:
    t0 = time.perf_counter()
    sim = simulate(n, motion="sphere", seed=1)
    t1 = time.perf_counter()
    run = run_calibration(sim.recording)
    t2 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        page = write_calibration_report(run, Path(tmp) / "rep")
        t3 = time.perf_counter()
        size = sum(p.stat().st_size for p in page.parent.iterdir())
    print(f"{n} samples: simulate {t1 - t0:.2f} s, calibrate ({run.calibration.model}) {t2 - t1:.2f} s, "
          f"report {t3 - t2:.2f} s ({size / 1e6:.1f} MB written)")
    return 0 if t3 - t2 <= LIMIT_S else 1


if __name__ == "__main__":
    sys.exit(main(int(float(sys.argv[1])) if len(sys.argv) > 1 else 1_000_000))
