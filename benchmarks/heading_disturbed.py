"""What the heading page's 'disturbed' share means on the tuning recordings (issue 21 item 4).

For each BROAD trial of the tuning set (benchmarks/real/manifest.toml), calibrated once on the undisturbed tuning
trial broad_01 (the same IMU), ``compute_heading`` flags samples whose |b| or dip leave the thresholds; the
magnetic heading is compared with the optical reference (one constant offset removed, as bench_real does), over
the samples the reference covers and the tilt is trusted. Prints, per trial: the disturbed share, and the RMS
heading error of all, undisturbed and disturbed samples.

The calibration is bench_real's for broad_01: compasscal's default (auto) on the trial's fitting part
(``bench_real.split``, its first FIT_FRACTION), the one bench_real scores. On the whole trial auto refuses
(residual structure: predicted above --max-heading-error), and a refused calibration is none to judge headings by;
broad_01's own row is scored on its held-back part only, so the fit's own samples do not flatter it.

    python benchmarks/heading_disturbed.py
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent / "real"))

from bench_real import FIT_FRACTION, split  # noqa: E402
from realdata import REAL, body_to_ned, remove_offset, yaw_pitch_tilt  # noqa: E402
from scoring import load_manifest  # noqa: E402

from compasscal import calibrate, read_recording  # noqa: E402
from compasscal.data.axes import remap  # noqa: E402
from compasscal.heading.table import compute_heading  # noqa: E402


def _trial(short: str) -> Path:
    return next(p for p in (REAL / "broad").glob(f"{short}_*.csv") if not p.name.endswith(".ref.csv"))


def _read(path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = remap(read_recording(path, units="uT"), "flu")
    ref = np.genfromtxt(path.with_suffix(".ref.csv"), delimiter=",", names=True)
    return rec, np.column_stack([ref["qw"], ref["qx"], ref["qy"], ref["qz"]])


def main() -> int:
    manifest = load_manifest()
    tuning = sorted(name for name, which in manifest.items() if which == "tuning" and name.startswith("broad_"))
    base, _ = _read(_trial("broad_01"))
    fit_rows, held_back = split(len(base))
    cal = calibrate(base.select(fit_rows))
    print(f"calibration: broad_01's first {FIT_FRACTION:.0%} (bench_real's fitting part), model {cal.model}")
    print("| trial | disturbed % | RMS all (deg) | RMS undisturbed (deg) | RMS disturbed (deg) |")
    print("|---|---|---|---|---|")
    for short in tuning:
        path = _trial(short)
        rec, q = _read(path)
        if short == "broad_01":
            rec, q = rec.select(held_back), q[held_back]
        table = compute_heading(rec, cal)
        ok = np.all(np.isfinite(q), axis=1) & ~table.unreliable
        yaw, _, _ = yaw_pitch_tilt(body_to_ned(q[ok]))
        err, _ = remove_offset(table.heading_mag_deg[ok] - yaw)
        dist = table.disturbed[ok]

        def rms(x):
            return f"{np.sqrt(np.mean(x ** 2)):.2f}" if x.size else "-"
        name = f"{path.stem} (held back)" if short == "broad_01" else path.stem
        print(f"| {name} | {100 * dist.mean():.1f} | {rms(err)} | {rms(err[~dist])} | {rms(err[dist])} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
