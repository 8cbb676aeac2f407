"""The vehicle z-sign check (``compasscal.vehicle.z_sign``) on a simulated grid: right and mirrored (mz negated in
the turn and the vehicle-level pose) recordings, the statistic z and the chi2/dof ratio of each, and what the rule
decides. Where ``Z_SIGN_SIGMA`` and ``Z_SIGN_CHI2_RATIO`` and their comments' numbers come from.

Grid (``simulate_vehicle``, 3 deg level poses where the turn tilts more than 8 deg):
  noise  seeds 0-1; turn tilt 0, 0.5, 1, 3, 6, 10 deg; offsets as simulated, the sensor's z offset -415 counts
         (~ -Bz) or a vehicle z hard iron of -500 counts (~ -F); white noise (1.5 counts), AR(1) phi 0.9, 0.99,
         0.995 added (innovation 1 count: 2.3-10 counts marginal, the bench's noise unchanged) or phi 0.99 at the
         bench's 1.5 counts; no model error; 2000 turn samples
  model  seeds 0-1; the same tilts; standing or circling at 2 m/s^2; white or AR(1) 0.99 added; an unmodelled 3 %
         z soft iron, 3 % vehicle soft iron, the bench in a 2 % stronger field, or the magnetometer turned 1 deg
         about x against the accelerometer
  model2 seeds 2-3; tilt 0, 0.5, 1, 2, 3, 6 deg; standing or circling; white, AR(1) 0.99 or 0.995 added; a 2 deg
         rotation, 5 % vehicle soft iron, or all of 3 % soft iron, 3 % z soft iron, 2 % bench field and 1 deg;
         500 and 2000 turn samples
  null   seeds 0-4; tilt 0; standing or circling; every noise; 500 and 2000 samples
  n      seeds 0-1; tilt 0.5, 1, 3; standing or circling; offsets as simulated or -1 F; white or AR 0.99; 500 samples

    .venv/bin/python benchmarks/z_sign_grid.py [noise model model2 null n] [--soft-iron] [--calibrate]

``--turn-only``: the turn alone held to turn-only's own fit (no bench), as ``check_mounted_z_sign`` does for
turn-only. ``--soft-iron``: each hypothesis with tilt-aware's horizontal soft iron (as where it fitted one). ``--calibrate``:
the statistic's standard error against 20 noise draws of one geometry. Prints a row per case and a summary; writes
nothing.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import itertools
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from compasscal.core.errors import CompassCalError  # noqa: E402
from compasscal.simulation.vehicle import SIM_SITE, simulate_vehicle  # noqa: E402
from compasscal.vehicle import z_sign  # noqa: E402
from compasscal.vehicle.common import Site, wmm  # noqa: E402
from compasscal.vehicle.steps import bench_step, prepare  # noqa: E402
from compasscal.vehicle.turn_only import turn_only  # noqa: E402

SITE = Site(SIM_SITE["lat"], SIM_SITE["lon"], SIM_SITE["alt_km"], SIM_SITE["date"])

MOUNTED = ("turn", "vehicle_level")
OFFSETS = {"as simulated": (-2.5, -41.0), "o_z ~ -Bz": (-415.0, -41.0), "h_z ~ -F": (-2.5, -500.0)}
NOISES = ("white", "0.9 add", "0.99 add", "0.995 add", "0.99 same")
GRIDS = {
    "noise": lambda: itertools.product((0, 1), (0.0, 0.5, 1.0, 3.0, 6.0, 10.0), (0.0,), OFFSETS, NOISES, ("none",),
                                       (2000,)),
    "model": lambda: itertools.product((0, 1), (0.0, 0.5, 1.0, 3.0, 6.0, 10.0), (0.0, 2.0), ("as simulated",),
                                       ("white", "0.99 add"), ("zsi3", "vsi3", "bench2", "rot1"), (2000,)),
    "model2": lambda: itertools.product((2, 3), (0.0, 0.5, 1.0, 2.0, 3.0, 6.0), (0.0, 2.0), ("as simulated",),
                                        ("white", "0.99 add", "0.995 add"), ("rot2", "vsi5", "all"), (500, 2000)),
    "null": lambda: itertools.product((0, 1, 2, 3, 4), (0.0,), (0.0, 2.0), ("as simulated",), NOISES, ("none",),
                                      (500, 2000)),
    "n": lambda: itertools.product((0, 1), (0.5, 1.0, 3.0), (0.0, 2.0), ("as simulated", "h_z ~ -F"),
                                   ("white", "0.99 add"), ("none",), (500,)),
}


def _with_mag(rec, mag):
    return dataclasses.replace(rec, mag=mag)


def _ar_noise(n: int, phi: float, innovation: float, seed: int) -> np.ndarray:
    """AR(1) noise per axis, started in its stationary state."""
    w = np.random.default_rng(seed).normal(0.0, innovation, (n, 3))
    out = np.empty_like(w)
    x = w[0] / math.sqrt(1.0 - phi * phi)
    for i in range(n):
        x = phi * x + w[i]
        out[i] = x
    return out


def _rot_x(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def recordings(seed, tilt, cp, offsets, noise, err, n_turn, noise_seed=None):
    """The four recordings of one case (right), with its model error and noise."""
    oz, hz = OFFSETS[offsets]
    sensor, total = np.array([6.0, -4.0, oz]), np.array([18.5, 18.0, oz + hz])
    level = dict(vehicle_level_tilt_deg=3.0, bench_level_tilt_deg=3.0) if tilt > 8 else {}
    sim = simulate_vehicle(seed=seed, tilt_deg=tilt, centripetal_mps2=cp, n_turn=n_turn, sensor_offset=sensor,
                           total_offset=total, vehicle_soft_iron={"vsi3": 0.03, "vsi5": 0.05, "all": 0.03}.get(err, 0.0),
                           **level)
    recs = {k: v for k, v in sim.recordings.items() if k != "reference"}
    for k in MOUNTED:
        m = np.asarray(recs[k].mag, dtype=float).copy()
        if err in ("zsi3", "all"):      # a 3 % vehicle z soft iron no model has
            m[:, 2] = (m[:, 2] - total[2]) * 1.03 + total[2]
        if err in ("rot1", "rot2", "all"):   # the magnetometer turned against the accelerometer since the bench
            m = (m - total) @ _rot_x(2.0 if err == "rot2" else 1.0).T + total
        if noise != "white":
            phi, kind = float(noise.split()[0]), noise.split()[1]
            innovation = 1.0 if kind == "add" else 1.5 * math.sqrt(1.0 - phi * phi)
            m = m + _ar_noise(len(m), phi, innovation, (1000 * seed if noise_seed is None else noise_seed)
                              + MOUNTED.index(k))
        recs[k] = _with_mag(recs[k], m)
    if err in ("bench2", "all"):        # the bench in a 2 % stronger field
        for k in ("bench", "bench_level"):
            recs[k] = _with_mag(recs[k], (np.asarray(recs[k].mag, dtype=float) - sensor) * 1.02 + sensor)
    return recs


def compare(recs, mirror: bool, soft_iron: bool, alone: bool = False):
    """z_sign's comparison against the bench, or (``alone``) the turn alone against turn-only's own fit."""
    flip = np.array([1.0, 1.0, -1.0])
    got = {k: _with_mag(recs[k], np.asarray(recs[k].mag) * flip) if mirror else recs[k] for k in MOUNTED}
    turn = prepare("turn", got["turn"])
    if alone:
        result = turn_only(turn, SITE)
        ref = z_sign._turn_only_reference(result, wmm(SITE)["inclination_deg"])
        return z_sign._compare(ref, turn, None, soft_iron=False)
    bench = bench_step(prepare("bench", recs["bench"]))
    return z_sign._compare(bench, turn, prepare("vehicle_level", got["vehicle_level"]), soft_iron=soft_iron)


def run_grid(names, soft_iron: bool, alone: bool = False, seeds=None) -> list[dict]:
    rows = []
    for name in names:
        for case in GRIDS[name]():
            seed, tilt, cp, offsets, noise, err, n = case
            if seeds is not None and seed not in seeds:
                continue
            recs = recordings(*case)
            for mirror in (False, True):
                try:
                    found = compare(recs, mirror, soft_iron, alone)
                except CompassCalError as err:   # turn-only refusing its own fit (a tilted level pose and so on)
                    print(case, mirror, f"not fitted: {str(err)[:80]}")
                    continue
                if found is None:
                    print(case, mirror, "too few samples")
                    continue
                z, chi2, hard_iron = found
                row = dict(grid=name, seed=seed, tilt=tilt, cp=cp, offsets=offsets, noise=noise, err=err, n=n,
                           mirror=mirror, z=z, given=chi2[1], negated=chi2[-1], verdict=z_sign._decide(z, chi2))
                rows.append(row)
                print(f"{name:6s} seed {seed} tilt {tilt:4.1f} cp {cp:g} {offsets:12s} {noise:9s} {err:6s} n {n:4d} "
                      f"{'mirror' if mirror else 'right '} z {z:+8.2f} chi2 {chi2[1]:7.2f} / {chi2[-1]:7.2f} "
                      f"hard iron {hard_iron[1]:.2f} / {hard_iron[-1]:.2f} F -> {row['verdict']}", flush=True)
    return rows


def summary(rows: list[dict]) -> None:
    # the statistic toward the wrong sign: z for right recordings (> 0 prefers negated), -z for mirrored ones
    wrong = [dict(r, toward=(r["z"] if not r["mirror"] else -r["z"]),
                  ratio=(r["given"] / r["negated"] if not r["mirror"] else r["negated"] / r["given"])) for r in rows]
    bad = [r for r in rows if r["verdict"] == ("as given" if r["mirror"] else "negated")]
    right = [r for r in rows if not r["mirror"]]
    print(f"\n{len(rows)} rows; right refused: {sum(r['verdict'] == 'negated' for r in right)} of {len(right)}; "
          f"a wrong verdict either way: {len(bad)}")
    against = [r for r in wrong if r["toward"] > 0]
    if against:
        top = max(against, key=lambda r: r["toward"])
        big = max(against, key=lambda r: r["ratio"])
        sig = [r for r in against if r["toward"] > z_sign.Z_SIGN_SIGMA]
        print(f"toward the wrong sign: z up to {top['toward']:.2f} (ratio {top['ratio']:.2f}, {top['err']}, tilt "
              f"{top['tilt']:g}, cp {top['cp']:g}, {top['noise']}, n {top['n']}); ratio up to {big['ratio']:.2f} "
              f"(z {big['toward']:.2f}); ratio where z > {z_sign.Z_SIGN_SIGMA:g}: up to "
              f"{max((r['ratio'] for r in sig), default=float('nan')):.2f} ({len(sig)} rows)")
    level = [r for r in wrong if r["tilt"] == 0.0 and r["err"] == "none"]
    if level:
        print(f"level, no model error ({len(level)} rows): |z| up to {max(abs(r['z']) for r in level):.2f}, ratio "
              f"{min(r['ratio'] for r in level):.2f}-{max(r['ratio'] for r in level):.2f}")
    table = collections.defaultdict(list)
    for r in rows:
        if r["mirror"]:
            table[(r["noise"], r["tilt"], r["err"] != "none")].append(r)
    print("\nmirrored recordings: z (correct sign > 0), ratio as given / negated, and the verdicts")
    for (noise, tilt, err), rs in sorted(table.items()):
        z = [r["z"] for r in rs]
        ratio = [r["given"] / r["negated"] for r in rs]
        count = collections.Counter(r["verdict"] for r in rs)
        print(f"  {noise:9s} tilt {tilt:4.1f} {'model error' if err else 'no error   '}  z {min(z):+7.2f}..{max(z):+8.2f}"
              f"  ratio {min(ratio):6.2f}..{max(ratio):7.2f}  refused {count['negated']}/{len(rs)}"
              f"  small gap {count['small gap']}  untold {count['untold']}")


def calibrate() -> None:
    """The standard error the statistic uses against the spread of the gap over 20 noise draws of one geometry."""
    for tilt, noise, cp, err in [(3.0, "0.99 add", 0.0, "none"), (0.0, "0.99 add", 0.0, "none"),
                                 (3.0, "0.9 add", 0.0, "none"), (1.0, "0.9 add", 0.0, "none"),
                                 (0.0, "0.99 add", 2.0, "rot1")]:
        got = []
        for k in range(20):
            found = compare(recordings(0, tilt, cp, "as simulated", noise, err, 2000, noise_seed=7000 + 10 * k),
                            False, False)
            assert found is not None
            z, chi2, _ = found
            gap = chi2[1] - chi2[-1]     # the mean gap up to the dof's scale: its spread against the z it gave
            got.append((gap, gap / z if z else float("nan")))
        g = np.array(got)
        print(f"tilt {tilt:g} {noise} cp {cp:g} {err}: gap {g[:, 0].mean():+.3f}, spread over noise draws "
              f"{g[:, 0].std(ddof=1):.3f}, the statistic's standard error (median) {np.median(np.abs(g[:, 1])):.3f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("grids", nargs="*", help=f"of {', '.join(GRIDS)} (default all)")
    ap.add_argument("--soft-iron", action="store_true")
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--turn-only", action="store_true", help="the turn alone, against turn-only's own fit")
    ap.add_argument("--seeds", type=int, nargs="+", help="only these seeds of the grids")
    args = ap.parse_args(argv)
    unknown = sorted(set(args.grids) - set(GRIDS))
    if unknown:
        ap.error(f"unknown grid {', '.join(unknown)}; use {', '.join(GRIDS)}")
    t0 = time.time()
    if args.calibrate:
        calibrate()
    else:
        summary(run_grid(args.grids or list(GRIDS), args.soft_iron, args.turn_only, args.seeds))
    print(f"\n{time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
