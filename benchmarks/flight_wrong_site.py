"""What a wrong site (--lat/--lon) does to an in-flight fit of raw readings, on the shared ArduPilot logs.

    .venv/bin/python benchmarks/flight_wrong_site.py [--fine]

Each flown log with raw readings (not residual mode: the PX4 logs' still fits have their own site check,
``still.RESIDUAL_SHARE_MAX``) is fitted at its own GPS site and at wrong ones given as --lat/--lon (the log's
position withheld, as for a log without GPS): 40 deg of latitude off either way (over 85 deg: 80 the other way)
and the opposite hemisphere; ``--fine`` adds 2-20 deg of latitude and 20-180 deg of longitude. Printed per compass:
accepted or the refusal, the model, the offsets and their change from the right site's, the held-back residual
(plain, mGauss) and its share of the model field, the gap of ``|raw - o - c s|`` to the model's strength, the
predicted heading error. Split per benchmarks/real/manifest.toml (a threshold is set on the tuning rows only).
Prints only; writes nothing.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import compasscal.flight.workflow as workflow  # noqa: E402
from compasscal.core.errors import CompassCalError  # noqa: E402
from compasscal.core.units import convert_field  # noqa: E402
from compasscal.flight.inputs import read_flight  # noqa: E402
from compasscal.flight.samples import with_fix  # noqa: E402

DATA = HERE.parent / ".." / "shared" / "data" / "logs"   # as bench_flight (../shared/data beside the checkout)
#: the flown logs with raw readings (the other shared logs: too few samples, or PX4 residual mode)
LOGS = [("tuning", "arduplane_sitl_vtol.tlog"), ("judging", "dronekit_la_log171.bin"),
        ("judging", "arduplane_423_center_0003.bin")]


def sites(lat: float, lon: float, alt: float, fine: bool) -> dict[str, tuple[float, float, float]]:
    out = {"right": (lat, lon, alt), "lat+40": (lat + 40 if lat + 40 <= 85 else lat - 80, lon, alt),
           "lat-40": (lat - 40 if lat - 40 >= -85 else lat + 80, lon, alt), "opposite hemisphere": (-lat, lon, alt)}
    if fine:
        for d in (2, 5, 10, 20):
            out[f"lat+{d}"], out[f"lat-{d}"] = (lat + d, lon, alt), (lat - d, lon, alt)
        for d in (20, 40, 90, 180):
            out[f"lon+{d}"] = (lat, (lon + d + 180) % 360 - 180, alt)
    return out


def row(split: str, name: str, inst: int, site: str, p, right_offset: dict[int, np.ndarray]) -> str:
    head = f"| {split} | {name} | {inst} | {site} ({p[0]:.1f}, {p[1]:.1f}) |"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            c = workflow.run_flight(name, instances=inst, position=p).compasses[inst]
    except CompassCalError as exc:
        return f"{head} refused: {type(exc).__name__}: {str(exc)[:120]} | | | | | |"
    f, smp = c.fit, c.samples
    mg = convert_field(1.0, f.units, "mgauss")
    strength = float(np.median(np.linalg.norm(smp.field_ned, axis=1)))
    s = smp.signal if f.with_signal and smp.signal is not None else None
    x = smp.raw - f.offset - (0.0 if s is None else s[:, None] * f.coefficients)
    gap = float(np.median(np.linalg.norm(x, axis=1))) / strength - 1
    if site == "right":
        right_offset[inst] = f.offset
    moved = float(np.linalg.norm(f.offset - right_offset[inst])) * mg if inst in right_offset else float("nan")
    return (f"{head} accepted: {f.structure}{' + I' if f.with_signal else ''} | {np.linalg.norm(f.offset) * mg:.0f} "
            f"/ {moved:.0f} | {f.heldout_plain * mg:.1f} ({100 * f.heldout_plain / strength:.1f} %) | "
            f"{100 * gap:+.1f} % | {f.predicted_heading_error_deg:.2f} | {strength * mg:.0f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fine", action="store_true", help="also 2-20 deg of latitude and 20-180 deg of longitude")
    args = ap.parse_args()
    print("| set | log | compass | site (lat, lon) | result | offsets / moved from the right site's (mG) | held-back "
          "plain (mG, share of the model field) | strength gap | predicted heading error (deg) | model field (mG) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for split, name in LOGS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            log = read_flight(DATA / name)
        pos = log.position.values[with_fix(log.position.values)]
        lat, lon, alt = (float(v) for v in np.median(pos, axis=0))
        withheld = replace(log, position=None)   # as a log without GPS: the site given is the one used
        workflow.read_flight = lambda path, units=None: withheld   # type: ignore[assignment]
        right_offset: dict[int, np.ndarray] = {}
        for inst in sorted(log.mags):
            for site, p in sites(lat, lon, alt, args.fine).items():
                print(row(split, name, inst, site, p, right_offset))


if __name__ == "__main__":
    main()
