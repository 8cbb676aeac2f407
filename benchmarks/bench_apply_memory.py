"""``compasscal apply``'s peak resident size against the rows of a streamed CSV: it must stay flat (one block's
memory), as the README says, not grow with the recording.

    .venv/bin/python benchmarks/bench_apply_memory.py [--rows 1000000 4000000] [--keep DIR]

The recording is BROAD trial 03 (../shared/data/real/broad, hand-held slow rotation, uT, FLU axes) tiled to each
length with 0.05 of jitter on every column and a time column that keeps running (the file is written in a
temporary directory and deleted after, unless --keep). The calibration is ``compasscal calibrate`` of the trial
itself. Each ``apply`` runs in its own process; its peak resident size is the kernel's (``os.wait4``'s ru_maxrss),
its wall time measured around it. Flat means: the largest run's peak within 10 % of the smallest's.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TRIAL = ROOT.parent / "shared" / "data" / "real" / "broad" / "broad_03_undisturbed_slow_rotation_C.csv"
#: the trial's sample interval, s (71.4 Hz after the decimation by 4)
DT_S = 0.014
#: the largest peak over the smallest that still counts as flat
FLAT_RATIO = 1.10


def tiled(rows: int, out: Path, seed: int = 1) -> None:
    """``rows`` rows of the trial repeated, with jitter (repeats are not identical rows) and a running time."""
    trial = np.nan_to_num(np.genfromtxt(TRIAL, delimiter=",", skip_header=1), nan=0.0)
    rng = np.random.default_rng(seed)
    with open(out, "w") as handle:
        handle.write("t,mx,my,mz,ax,ay,az,gx,gy,gz\n")
        done = 0
        while done < rows:
            block = trial[:min(len(trial), rows - done)].copy()
            block[:, 1:] += rng.normal(0.0, 0.05, (len(block), 9))
            block[:, 0] = (done + np.arange(len(block))) * DT_S
            np.savetxt(handle, block, fmt="%.6g", delimiter=",")
            done += len(block)


def measured(command: list[str]) -> tuple[float, float]:
    """(peak resident size MiB, wall time s) of ``command`` run alone in its own process."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    start = time.perf_counter()
    with tempfile.TemporaryFile() as said:   # not a pipe: a child writing more than a pipe holds would block
        proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=said)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - start
        said.seek(0)
        error = said.read().decode(errors="replace")
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({proc.returncode}): {error.strip()}")
    return usage.ru_maxrss / 1024.0, wall   # Linux: KiB


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, nargs="+", default=[1_000_000, 4_000_000])
    parser.add_argument("--keep", type=Path, default=None, help="write the files here and keep them")
    args = parser.parse_args(argv)
    if not TRIAL.is_file():
        print(f"skipped: {TRIAL} not found")
        return 0
    cli = [sys.executable, "-m", "compasscal"]
    with tempfile.TemporaryDirectory() as tmp:
        where = args.keep or Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        cal = where / "cal.json"
        subprocess.run(cli + ["calibrate", "-q", str(TRIAL), "--axes", "flu", "--units", "uT", "-o", str(cal)],
                       env=dict(os.environ, PYTHONPATH=str(ROOT)), check=True, stdout=subprocess.DEVNULL)
        print("| rows | CSV MiB | peak RSS MiB | wall s | us/row |")
        print("|---:|---:|---:|---:|---:|")
        peaks = []
        for rows in args.rows:
            csv = where / f"tiled_{rows}.csv"
            tiled(rows, csv)
            peak, wall = measured(cli + ["apply", str(cal), str(csv), "--axes", "flu", "--units", "uT",
                                         "-o", str(where / "out.csv")])
            peaks.append(peak)
            print(f"| {rows:,} | {csv.stat().st_size / 2 ** 20:.0f} | {peak:.0f} | {wall:.1f} | "
                  f"{1e6 * wall / rows:.2f} |", flush=True)
            if args.keep is None:
                csv.unlink()
                (where / "out.csv").unlink()
    flat = max(peaks) <= FLAT_RATIO * min(peaks)
    print(f"\npeak RSS {'flat' if flat else 'GROWS'}: largest {max(peaks):.0f} MiB, smallest {min(peaks):.0f} MiB "
          f"(flat within {100 * (FLAT_RATIO - 1):.0f} %)")
    return 0 if flat else 1


if __name__ == "__main__":
    sys.exit(main())
