"""Vehicle calibration methods side by side on one simulated vehicle (and a small Monte Carlo).

The paper's compass (raw counts, Table 1 scales 471.5/504/504.5 and total offset (18.5, 18, -43.5), dip 59 deg 31',
1.5 counts noise) on a vehicle whose "level" poses are tilted 3 deg and whose turn wobbles by up to 3 deg. Methods:
the full rotation of the mounted compass (the reference a large vehicle cannot do), the paper's four steps,
tilt-aware, turn-only with WMM2025 (no bench), known heading (one pose, bench W). Figures: offset error against the
truth and the worst heading error over 360 deg of yaw, level and at 10 deg tilt (noise-free attitudes,
tilt-compensated with the true pitch and roll). A second vehicle adds 5 % of horizontal soft iron, which only the
full rotation can see. A simulated car drive (``compasscal.simulation.driving``: standing, circles in a sloped lot, a
town drive; body roll and pitch, gyro bias, phone mounts) scores turn-only and the 2-D ellipse peer on the town drive
with the true attitude, as a firmware applies the calibration.

    .venv/bin/python benchmarks/bench_vehicle.py [--seeds 10] [--output benchmarks/results_vehicle.md]
    .venv/bin/python benchmarks/bench_vehicle.py --only-roll [--roll-seeds 3]   # the body-roll table alone
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from compasscal.pipeline import run_joint_or_full  # noqa: E402
from compasscal.estimators import gravity
from compasscal.vehicle import methods, steps, simulate_vehicle, worst_heading_error_deg  # noqa: E402
from compasscal.simulation.vehicle import SIM_SITE  # noqa: E402
from compasscal.simulation.driving import DRIVE_SITE, simulate_drive  # noqa: E402
from compasscal.core.errors import CompassCalError  # noqa: E402
from compasscal.geometry.heading import pitch_roll_from_accel  # noqa: E402
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent / "real"))
from peers.ellipse2d import horizontal_calibration  # noqa: E402
from realdata import static_level  # noqa: E402

SITE = methods.Site(SIM_SITE["lat"], SIM_SITE["lon"], SIM_SITE["alt_km"], SIM_SITE["date"])
ORDER = ("full rotation (reference)", "paper", "tilt-aware", "turn-only (WMM)", "known heading")


def run_all(seed: int, tilt_deg: float = 3.0, soft_iron: float = 0.0) -> tuple[dict, dict]:
    sim = simulate_vehicle(seed=seed, tilt_deg=tilt_deg, vehicle_soft_iron=soft_iron)
    p = {k: steps.prepare(k, r) for k, r in sim.recordings.items()}
    bench = steps.bench_step(p["bench"])
    out: dict[str, dict] = {}
    t0 = time.perf_counter()
    ref = run_joint_or_full(sim.recordings["reference"]).calibration
    out[ORDER[0]] = {"offset": ref.offset, "matrix": ref.matrix, "std": ref.offset_std,
                     "time": time.perf_counter() - t0}
    runs = {
        "paper": lambda: methods.paper(bench, p["bench_level"], p["turn"], p["vehicle_level"]),
        "tilt-aware": lambda: methods.tilt_aware(bench, p["turn"], p["vehicle_level"], p["bench_level"]),
        "turn-only (WMM)": lambda: methods.turn_only(p["turn"], SITE),
        "known heading": lambda: methods.known_heading(p["vehicle_level"], SITE, sim.truth["heading_deg"],
                                                       bench=bench, turn=p["turn"]),
    }
    for name, fn in runs.items():
        t0 = time.perf_counter()
        r = fn()
        out[name] = {"offset": r.offset, "matrix": r.matrix, "std": r.offset_std, "time": time.perf_counter() - t0,
                     "warnings": r.warnings}
    for r in out.values():
        r["error"] = r["offset"] - sim.total_offset
        r["heading_level"] = worst_heading_error_deg(r["offset"], r["matrix"], sim.truth, 0.0)
        r["heading_tilt10"] = worst_heading_error_deg(r["offset"], r["matrix"], sim.truth, 10.0)
    return out, sim.truth


#: driving scenarios: (label, simulate_drive keywords)
DRIVES = (("lot sloped 2 deg, circles both ways, phone level", {}),
          ("flat lot, no body roll or gyro bias", {"lot_slope_deg": 0.0, "roll_deg_per_mps2": 0.0,
                                                   "gyro_bias_rad_s": 0.0}),
          ("circles one way only", {"both_directions": False}),
          ("no standing before the circles", {"stand_s": 0.05}),
          ("gyro bias 10 mrad/s, one way", {"gyro_bias_rad_s": 0.01, "both_directions": False}),
          ("phone pitched 60 deg in a holder", {"mount_deg": (3.0, 60.0, -5.0)}))


def drive_rows(seeds: range) -> list[str]:
    """Heading RMS (deg) over the town drive, true attitude, fitted on standing + circles; mean over ``seeds``."""
    site = methods.Site(DRIVE_SITE["lat"], DRIVE_SITE["lon"], DRIVE_SITE["alt_km"], DRIVE_SITE["date"])
    lines = ["| drive | true calibration (noise floor) | 2-D ellipse, static level frame | 2-D ellipse, turn-only's "
             "level frame | turn-only | turn-only level frame |", "|---|---|---|---|---|---|"]
    for label, kw in DRIVES:
        got: dict[str, list[float]] = {"truth": [], "2-D ellipse": [], "2-D same frame": [], "turn-only": []}
        source = set()
        for seed in seeds:
            sim = simulate_drive(seed=seed, **kw)
            turn = sim.select("standing", "circles")
            g = geomag_field(site)
            pitch, roll, _ = static_level(turn)
            cal, _ = horizontal_calibration(turn, g[0], g[1], pitch, roll)
            got["truth"].append(sim.heading_rms_deg(sim.offset_uT, sim.matrix))
            got["2-D ellipse"].append(sim.heading_rms_deg(cal.offset, cal.matrix))
            try:
                r = methods.turn_only(steps.prepare("turn", turn), site)
                got["turn-only"].append(sim.heading_rms_deg(r.offset, r.matrix))
                source.add(r.quality["gravity_info"].get("level_frame_source", r.quality["gravity_mode"]))
                p_, r_ = pitch_roll_from_accel(-r.quality["level_frame_down"])
                same, _ = horizontal_calibration(turn, g[0], g[1], float(p_), float(r_))
                got["2-D same frame"].append(sim.heading_rms_deg(same.offset, same.matrix))
            except CompassCalError as exc:
                got["turn-only"].append(float("nan"))
                got["2-D same frame"].append(float("nan"))
                source.add(f"refused: {exc}")
        lines.append(f"| {label} | {np.mean(got['truth']):.2f} | {np.mean(got['2-D ellipse']):.2f} | "
                     f"{np.mean(got['2-D same frame']):.2f} | {np.mean(got['turn-only']):.2f} | "
                     f"{', '.join(sorted(source))} |")
    return lines


#: body roll against the level frame: (label, simulate_drive keywords); a flat lot, so that the steady roll is the
#: only difference between the car at rest and the gyro's rotation axis while circling
ROLL_DRIVES = tuple((f"{'one way' if not both else 'both ways'}, {k:g} deg/(m/s^2)",
                     {"lot_slope_deg": 0.0, "roll_deg_per_mps2": k, "both_directions": both})
                    for both in (False, True) for k in (0.5, 1.0, 1.5))


def roll_frame_rows(seeds: range) -> list[str]:
    """Turn-only's level frame under body roll (issue 20): each frame's error against the true rotation axis of the
    steady circling and against the car at rest, and the town drive's heading RMS (true attitude) fitted in it; mean
    over ``seeds`` (deg). Frames: the rule (the gyro's axis, fitted on the steady-turning samples, ``vehicle.turn_roll``),
    the gyro's axis with every sample fitted (before), the still samples' (the 2-D ellipse peer's), the true one at
    rest, the true circling axis."""
    from unittest import mock
    from compasscal.geometry.attitude import tilt_deg_about
    from compasscal.geometry.heading import level_from_body_matrix
    from compasscal.simulation.sensor import body_rate
    site = methods.Site(DRIVE_SITE["lat"], DRIVE_SITE["lon"], DRIVE_SITE["alt_km"], DRIVE_SITE["date"])
    names = ("rule: gyro axis, steady samples", "gyro axis, every sample", "still samples", "true at rest",
             "true circling axis")
    lines = ["| drive | steady roll (deg) | true calibration | " + " | ".join(names) + " | rule's frame 1-sigma | "
             "rule's predicted level / realised level |", "|---|---:|---:|" + "---|" * len(names) + "---:|---|"]
    for label, kw in ROLL_DRIVES:
        got: dict[str, list[tuple[float, float, float]]] = {n: [] for n in names}
        roll, floor, sd, pred, real = [], [], [], [], []
        for seed in seeds:
            d = simulate_drive(seed=seed, **kw)
            rows = d.parts["circles"]
            w = body_rate(d.R_sensor_to_ned, 0.05)[rows]
            v = d.R_sensor_to_ned[rows][:, 2, :]
            rate = np.einsum("ni,ni->n", w, v)
            steady = np.abs(rate) > 0.9 * np.abs(rate).max()
            axis = (w[steady] * np.sign(rate[steady])[:, None]).sum(axis=0)
            axis /= np.linalg.norm(axis)
            rest = d.R_sensor_to_ned[d.parts["town"]][:, 2, :].mean(axis=0)
            rest /= np.linalg.norm(rest)
            roll.append(float(tilt_deg_about(axis[None], rest)[0]))
            floor.append(d.heading_rms_deg(d.offset_uT, d.matrix))
            turn = d.select("standing", "circles")
            prep = steps.prepare("turn", turn)
            still = level_from_body_matrix(*static_level(turn)[:2])[2]
            for n in names:
                if n.startswith("rule"):
                    r = methods.turn_only(prep, site)
                    sd.append(r.quality["gravity_info"]["level_frame_std_deg"])
                    assumed = sum((np.outer(t["delta"], t["delta"]) for t in r.terms.values()
                                   if t["kind"] == "assumed"), np.zeros((12, 12)))
                    pred.append(float(np.degrees(np.sqrt(_level_var(r, r.covariance - assumed)))))
                    real.append(float(np.degrees(np.sqrt(np.mean(d.level_heading_errors_rad(r.offset, r.matrix) ** 2)))))
                elif n.startswith("gyro"):
                    with mock.patch("compasscal.vehicle.turn_only.steady_turn", lambda *a: None):
                        r = methods.turn_only(prep, site)
                else:
                    down = {"still samples": still, "true at rest": rest, "true circling axis": axis}[n]
                    r = methods.turn_only(prep, site, level_frame=(down, 0.0))
                fd = np.asarray(r.quality["level_frame_down"])[None]
                got[n].append((float(tilt_deg_about(fd, axis)[0]), float(tilt_deg_about(fd, rest)[0]),
                               d.heading_rms_deg(r.offset, r.matrix)))
        cells = [f"{np.mean([g[2] for g in got[n]]):.2f} (frame {np.mean([g[0] for g in got[n]]):.2f} / "
                 f"{np.mean([g[1] for g in got[n]]):.2f})" for n in names]
        lines.append(f"| {label} | {np.mean(roll):.2f} | {np.mean(floor):.2f} | " + " | ".join(cells)
                     + f" | {np.mean(sd):.2f} | {np.sqrt(np.mean(np.square(pred))):.2f} / "
                       f"{np.sqrt(np.mean(np.square(real))):.2f} |")
    return lines


#: drives for the prediction's terms against the realised error (car soft iron off: no assumed term is wrong)
PREDICTION_DRIVES = (("model exact (no slope, roll, pitch, gyro bias)", {"lot_slope_deg": 0.0, "roll_deg_per_mps2": 0.0,
                                                                        "pitch_deg_per_mps2": 0.0,
                                                                        "gyro_bias_rad_s": 0.0}),
                     ("default (2-deg lot, both ways)", {}),
                     ("flat lot, stiff body", {"lot_slope_deg": 0.0, "roll_deg_per_mps2": 0.0}),
                     ("5-deg lot, 1 deg/(m/s^2) roll", {"lot_slope_deg": 5.0, "roll_deg_per_mps2": 1.0}),
                     ("tilted mount (5, 30, 10 deg)", {"mount_deg": (5.0, 30.0, 10.0)}),
                     ("one way, two circles", {"both_directions": False}),
                     ("one way, one circle", {"circles": 1, "both_directions": False}))


def _level_var(r, cov) -> float:
    """Mean over yaw of the level heading variance (rad^2) a covariance of (offset, W) gives."""
    from compasscal.quality import figures
    g = figures.heading_error_gradient(r.matrix, r.field_strength, r.dip_deg, 0.0)
    return float(np.mean(np.einsum("ni,ij,nj->n", g, cov, g)))


def prediction_rows(seeds: range) -> list[str]:
    """Turn-only's predicted level error, term by term, against the realised one over ``seeds`` (RMS over seeds of
    the yaw-mean 1-sigma, deg), and the Z offset's error against the part of its 1-sigma measured from the drive."""
    site = methods.Site(DRIVE_SITE["lat"], DRIVE_SITE["lon"], DRIVE_SITE["alt_km"], DRIVE_SITE["date"])
    lines = ["| drive | realised level (deg) | predicted | realised / predicted | of which: parameters | level frame | "
             "between circles | lot slope | heading coverage | Z offset error rms (uT) | Z error / measured 1-sigma (rms) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, kw in PREDICTION_DRIVES:
        real, pred, parts, ez, zs = [], [], {}, [], []
        for seed in seeds:
            d = simulate_drive(seed=seed, car_soft_iron=0.0, **kw)
            r = methods.turn_only(steps.prepare("turn", d.select("standing", "circles")), site)
            assumed = sum((np.outer(t["delta"], t["delta"]) for t in r.terms.values() if t["kind"] == "assumed"),
                          np.zeros((12, 12)))
            measured = {}
            for k, t in r.terms.items():
                if t["kind"] == "measured":
                    key = k.split("_x")[0].split("_y")[0].rstrip("_12").removesuffix("_")
                    measured[key] = measured.get(key, 0.0) + _level_var(r, np.outer(t["delta"], t["delta"]))
            measured["parameters"] = _level_var(r, r.covariance - assumed - sum(
                (np.outer(t["delta"], t["delta"]) for t in r.terms.values() if t["kind"] == "measured"),
                np.zeros((12, 12))))
            for k, v in measured.items():
                parts.setdefault(k, []).append(v)
            real.append(float(np.mean(d.level_heading_errors_rad(r.offset, r.matrix) ** 2)))
            pred.append(_level_var(r, r.covariance - assumed))
            down = np.asarray(r.quality["level_frame_down"])
            ez.append(float((r.offset - d.offset_uT) @ down))
            zs.append(ez[-1] / float(np.sqrt(down @ (r.covariance - assumed)[:3, :3] @ down)))

        def deg(v) -> str:
            return f"{np.degrees(np.sqrt(np.mean(v))):.3f}"
        lines.append(f"| {label} | {deg(real)} | {deg(pred)} | {np.sqrt(np.mean(real) / np.mean(pred)):.2f} | "
                     + " | ".join(deg(parts.get(k, [0.0])) for k in ("parameters", "level_frame", "between_circles",
                                                                     "lot_slope", "heading_coverage"))
                     + f" | {np.sqrt(np.mean(np.square(ez))):.2f} | {np.sqrt(np.mean(np.square(zs))):.2f} |")
    return lines


def geomag_field(site) -> tuple[float, float]:
    """(H, Z) in uT at the site (WMM2025)."""
    from compasscal import geomag
    r = geomag.field(site.lat_deg, site.lon_deg, site.alt_km, site.date)
    return float(r.horizontal_nT) / 1000.0, float(r.down_nT) / 1000.0


def table(out: dict) -> list[str]:
    lines = ["| method | offset error x, y, z (counts) | stated 1-sigma x, y, z | worst heading error level (deg) "
             "| at 10 deg tilt (deg) |", "|---|---|---|---|---|"]
    for name in ORDER:
        r = out[name]
        e, s = r["error"], r["std"]
        lines.append(f"| {name} | {e[0]:+.2f}, {e[1]:+.2f}, {e[2]:+.2f} | {s[0]:.2f}, {s[1]:.2f}, {s[2]:.2f} | "
                     f"{r['heading_level']:.3f} | {r['heading_tilt10']:.3f} |")
    return lines


def chi2_ppf(dof: int) -> float:
    """The chi-square 99.9 % quantile over its degrees of freedom (the mean square of ``dof`` normal draws)."""
    from scipy.stats import chi2
    return float(chi2.ppf(0.999, dof) / dof)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds", type=int, default=10, help="Monte Carlo vehicles (0: skip)")
    ap.add_argument("--prediction-seeds", type=int, default=10,
                    help="simulated drives per row of the prediction-terms table (0: skip)")
    ap.add_argument("--roll-seeds", type=int, default=3, help="simulated drives a row of the body-roll table (0: skip)")
    ap.add_argument("--only-roll", action="store_true", help="print only the body-roll level-frame table (no file)")
    ap.add_argument("--output", default=str(Path(__file__).with_name("results_vehicle.md")))
    args = ap.parse_args(argv)
    if args.only_roll:
        print("\n".join(roll_frame_rows(range(args.roll_seeds))))
        return 0

    md = ["# Vehicle calibration: the paper's procedure and better", "",
          "Generated by `benchmarks/bench_vehicle.py` (`compasscal.vehicle`). One simulated vehicle (seed "
          f"{args.seed}): the paper's compass in raw counts (scales 471.5/504/504.5 counts per field, total offset "
          "(18.5, 18, -43.5) = sensor (6, -4, -2.5) + vehicle (12.5, 22, -41)), dip 59 deg 31', 1.5 counts noise, "
          "2000 bench / 2000 turn (720 deg) / 200 + 200 level samples; the \"level\" poses are tilted 3 deg and the "
          "turn wobbles by up to 3 deg. Heading errors: worst over 360 deg of yaw (and 8 tilt directions at 10 deg), "
          "noise-free, tilt-compensated with the true attitude.", ""]
    for title, soft in (("Hard iron only (tilt 3 deg)", 0.0), ("With 5 % vehicle soft iron (tilt 3 deg)", 0.05)):
        out, _ = run_all(args.seed, 3.0, soft)
        md += [f"## {title}", ""] + table(out) + [""]
        if soft:
            warned = [n for n in ORDER[1:] if any("soft iron" in w for w in out[n].get("warnings", []))]
            md += [f"Soft-iron warning raised by: {', '.join(warned) or 'none'}. The paper's method and known "
                   "heading cannot correct it and keep a heading error of the order of the soft iron (5 % ~ 3 deg); "
                   "tilt-aware sees the field-strength scatter over the turn, fits the horizontal block of the "
                   "vehicle's soft iron from the turn and says that its coupling with the vertical stays unseen; "
                   "turn-only fits the horizontal ellipse anyway.", ""]
    if args.seeds:
        errs = {n: [] for n in ORDER}
        for seed in range(100, 100 + args.seeds):
            out, _ = run_all(seed, 3.0, 0.0)
            for n in ORDER:
                errs[n].append(out[n]["error"])
        md += [f"## Monte Carlo: {args.seeds} vehicles (tilt 3 deg, hard iron only)", "",
               "| method | RMS offset error x, y, z (counts) | largest component error (counts) |", "|---|---|---|"]
        for n in ORDER:
            e = np.array(errs[n])
            rms = np.sqrt(np.mean(e ** 2, axis=0))
            md.append(f"| {n} | {rms[0]:.2f}, {rms[1]:.2f}, {rms[2]:.2f} | {np.max(np.abs(e)):.2f} |")
        md.append("")
    md += ["## A simulated car drive (town drive scored with the true attitude; mean of seeds 0-2)", "",
           "Boston's field (Z / H ~ 2.6: a degree of level-frame error costs ~2.6 deg of heading), 20 Hz, circles of "
           "12 m radius at 5 m/s (2.1 m/s^2 centripetal), body roll 0.5 deg and pitch 0.3 deg per m/s^2, a 3 mrad/s "
           "gyro bias unless said; the car brakes and speeds up in straight lines, which the quasi-static test "
           "cannot tell from standing (|f| changes by 0.1 %, its direction by 3 deg per 0.5 m/s^2). The 2-D ellipse "
           "takes its level frame from the still samples, and again turn-only's level frame (the gyro's rotation "
           "axis), like `benchmarks/real`'s car peer. The frame is what separates the peer's own frame from turn-only; "
           "in the same frame turn-only is ahead where the lot slopes (it takes the field's inclination relative to "
           "the lot, from the accelerometer's gravity turning with the heading: `compasscal.vehicle.turn_lot`). "
           "Circles one way with the car standing at one heading first still pull the 2-D ellipse's centre (the body "
           "rolls in the circles, not while standing); turn-only fits the steady-turning samples only, each "
           "direction moved from its own rotation axis into the common frame (`compasscal.vehicle.turn_roll`; the "
           "body-roll table below).", ""]
    md += drive_rows(range(3)) + [""]
    if args.roll_seeds:
        md += [f"## Body roll and the level frame (town drive scored with the true attitude; mean of {args.roll_seeds} "
               "drives a row)", "",
               "A car rolls outward in a steady turn (roll gradient k per m/s^2 of lateral acceleration; 2.1 m/s^2 "
               "here) on a flat lot. Each cell: the town drive's heading RMS (deg) of turn-only fitted in that level "
               "frame, and (frame) its angle to the true rotation axis of the steady circling / to the car at rest. "
               "While circling the readings lie about the rotation axis, so that frame gives the car's calibration, "
               "right for the straight driving after it too; the frame at rest leaks tan(I) x the roll. The samples "
               "at another roll (standing, the ramps into and out of the circles) are what pulled the fit: the rule "
               "fits the steady-turning samples, each direction moved from its own axis into the common frame "
               "(`compasscal.vehicle.turn_roll`). Predicted: turn-only's predicted level 1-sigma (RMS over the "
               "drives; the assumed terms apart), realised: its level heading error (noise-free, 72 headings).", ""]
        md += roll_frame_rows(range(args.roll_seeds)) + [""]
    if args.prediction_seeds:
        md += [f"## Turn-only's predicted level error against the realised one ({args.prediction_seeds} simulated "
               "drives a row, car soft iron off)", "",
               "Realised: the calibration's heading error with the car level (true attitude, noise-free readings), "
               "RMS over 72 headings and the seeds; predicted: the predicted part (the assumed terms apart), "
               "yaw-mean 1-sigma, RMS over the seeds; the terms the same way. A ratio above 1 is an "
               "under-prediction (chi-square band at 0.1 %: up to "
               f"{np.sqrt(chi2_ppf(args.prediction_seeds)):.2f}). Z offset: along the level frame's vertical, against "
               "the predicted part of its 1-sigma.", ""]
        md += prediction_rows(range(args.prediction_seeds)) + [""]
    md += ["Reading the tables: the paper's X/Y offsets from the turn are fine, but its Z offset comes from two "
           "\"level\" poses whose 3 deg of tilt leak up to H sin(3 deg) ~ 13 counts of horizontal field into Z each; "
           "the tilt-aware fit uses every sample with its gravity direction and gets each component within a "
           "fraction of a count (the paper reports 2.5 counts of agreement). Turn-only needs no bench, but its Z "
           "offset rests on the z scale being equal to the horizontal one: the paper's sensor is 3.4 % off, hence "
           "~15 counts, which its stated uncertainty says. Known heading is as good as the heading it is given "
           "(0.5 deg assumed: ~2-3 counts of stated uncertainty) and, like the paper's method, cannot see soft "
           "iron. Every method's stated 1-sigma covers its error (the paper's includes the bias a tilted level pose "
           "can cause).", ""]
    text = "\n".join(md)
    print(text)
    Path(args.output).write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
