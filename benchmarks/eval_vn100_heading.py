"""Heading on a real car recording against the VN-100's own AHRS heading (and against the integrated gyro).

Data: ../shared/data/real/vn100_car_circles_aryaman.csv (VectorNav VN-100 on a car driven in circles, ~1030 deg
of yaw in 100 s at 40 Hz; mag in gauss, accel m/s^2, gyro rad/s, as the VN-100's $VNYMR sentence gives them) and
.ref.csv (the VN-100's yaw/pitch/roll as a quaternion w, x, y, z and yaw_deg). See ../shared/data/README.md.

Method: calibrate on the first half (in time), compute heading on the second half (held out), compare with the
VN-100 yaw: a constant offset (mounting, the VN-100's magnetic reference) is removed and reported separately; the
RMS and maximum of what remains are the heading error. Because the VN-100's yaw is itself magnetometer-based (its
own hard/soft-iron state inside the car is unknown), the same heading is also compared with the integrated gyro,
which knows nothing about the magnetic field (offset and a linear gyro-bias drift removed).

Calibration:
* "horizontal ellipse fit (benchmark-local)": this is a yaw-only recording, so only the X-Y hard and soft iron
  are determinable. The field is projected into the recording's mean level frame (mean gravity of the calibration
  half), a 2-D ellipse is fitted to its horizontal components (algebraic conic fit, all samples), and mapped to a
  circle of the model's horizontal intensity. The Z offset is not observable from a level turn: it is set so that
  the mean level Z equals the model's vertical component (like the paper's step 4 with the model as "Hz1"). This
  fit lives only in this script.
* "compasscal vehicle turn-only (product)": the PRODUCT's yaw-only procedure (compasscal.vehicle.run_vehicle,
  method turn-only, site ASSUMED as below) on (a) the same calibration window and (b) everything before the held-out
  circles (standing + straight + first circle). It is refused at the default --max-heading-error (its predicted
  heading error is several degrees); the rows labelled --max-heading-error 10 show what it gives when accepted.
  paper and tilt-aware are not applicable: they need a bench rotation of the module off the car (step 1).
* "pipeline auto": compasscal.pipeline.calibrate(model="auto") if it exists; its refusal is reported as a result.

Run:  .venv/bin/python benchmarks/eval_vn100_heading.py [--write benchmarks/results_vn100.md]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from compasscal.heading.conventions import check_conventions  # noqa: E402
from compasscal.core.limits import MAX_HEADING_ERROR_DEG  # noqa: E402
from compasscal.data.calibration import Calibration  # noqa: E402
from compasscal.geometry.rotations import as_rotation_matrix as _as_rotation_matrix  # noqa: E402
from compasscal.geometry.heading import (  # noqa: E402
    heading_from_rotation, level_from_body_matrix, pitch_roll_from_accel, tilt_compensated_heading, wrap180,
)
from compasscal.heading.table import compute_heading  # noqa: E402
from compasscal.io import read_recording  # noqa: E402
from compasscal.geometry.rotations import euler_from_R  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks" / "real"))
from realdata import horizontal_calibration, static_level, stats_vs_reference  # noqa: E402


#: third-party data stay outside the repository, in ../shared/data beside the checkout
DATA = ROOT / ".." / "shared" / "data" / "real" / "vn100_car_circles_aryaman.csv"
REF = DATA.with_name("vn100_car_circles_aryaman.ref.csv")
#: ASSUMED site and date (not in the log): Northeastern University, Boston (the repository's course), spring 2024.
#: They enter only the Z offset of the local fit and the dip/field checks; the compared heading is magnetic.
SITE = {"lat_deg": 42.339, "lon_deg": -71.089, "alt_km": 0.01, "date": "2024-03-01", "model": "igrf14"}
#: the product's turn-only fit is refused at the default --max-heading-error (it predicts several degrees, honestly: the car's field
#: changes between circles); for the comparison it is also run with this threshold, labelled as such
PRODUCT_MAX_HEADING_ERROR_DEG = 10.0


# ---------------------------------------------------------------------------------------------------- metrics
def stats_vs_gyro(heading_deg: np.ndarray, gyro_heading_deg: np.ndarray, t: np.ndarray) -> dict:
    """Against the integrated gyro: remove offset + linear drift (gyro bias) by least squares."""
    d = np.degrees(np.unwrap(np.radians(wrap180(heading_deg - gyro_heading_deg))))
    A = np.column_stack([np.ones_like(t), t - t[0]])
    coef, *_ = np.linalg.lstsq(A, d, rcond=None)
    r = wrap180(d - A @ coef)   # wrapped: a large error must not become a 360 deg unwrapping step
    return {"offset": float(wrap180(coef[0])), "drift_deg_s": float(coef[1]), "rms": float(np.sqrt(np.mean(r ** 2))),
            "max": float(np.max(np.abs(r)))}


def gyro_heading(gyro: np.ndarray, pitch_deg: np.ndarray, roll_deg: np.ndarray, t: np.ndarray) -> np.ndarray:
    """ZYX Euler heading rate psi_dot = (q sin(phi) + r cos(phi)) / cos(theta), integrated (trapezoid), deg."""
    th, ph = np.radians(pitch_deg), np.radians(roll_deg)
    rate = (gyro[:, 1] * np.sin(ph) + gyro[:, 2] * np.cos(ph)) / np.cos(th)
    return np.degrees(np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))]))


def harmonics(heading_deg: np.ndarray, ref_deg: np.ndarray) -> dict:
    """Offset-free difference decomposed into once- and twice-per-revolution terms of the heading (hard iron shows
    as the first harmonic, soft iron as the second)."""
    d = wrap180(heading_deg - ref_deg)
    d = wrap180(d - np.degrees(np.angle(np.mean(np.exp(1j * np.radians(d))))))
    psi = np.radians(ref_deg)
    A = np.column_stack([np.ones_like(psi), np.cos(psi), np.sin(psi), np.cos(2 * psi), np.sin(2 * psi)])
    c, *_ = np.linalg.lstsq(A, d, rcond=None)
    r = d - A @ c
    return {"first_deg": float(np.hypot(c[1], c[2])), "second_deg": float(np.hypot(c[3], c[4])),
            "rms_after_deg": float(np.sqrt(np.mean(r ** 2)))}


# ---------------------------------------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write", default=None, help="write the results as Markdown to this file")
    args = ap.parse_args(argv)
    from compasscal.geomag import field

    if not (DATA.is_file() and REF.is_file()):
        raise SystemExit(f"{DATA.name} (+ .ref.csv) not found: this benchmark reads ../shared/data "
                         "beside the checkout")
    rec = read_recording(DATA, units="gauss")
    ref = np.genfromtxt(REF, delimiter=",", names=True)
    q_wxyz = np.column_stack([ref["qw"], ref["qx"], ref["qy"], ref["qz"]])
    R_vn = _as_rotation_matrix(q_wxyz)
    euler_vn = np.degrees(euler_from_R(R_vn))
    yaw_vn = ref["yaw_deg"]
    t = rec.t_s
    lines: list[str] = []

    # ---- conventions: is the VN-100 what we assume (FRD body, NED, ZYX yaw clockwise, specific force)?
    conv = []
    conv.append(f"quaternion -> ZYX yaw (R_body_to_ned) vs yaw_deg: max |diff| {np.abs(wrap180(euler_vn[:, 0] - yaw_vn)).max():.1e} deg")
    dyaw = np.gradient(np.unwrap(np.radians(yaw_vn)), t)
    gz = rec.gyro_rad_s[:, 2]
    slope = float(np.sum(gz * dyaw) / np.sum(dyaw * dyaw))
    conv.append(f"gyro z vs d(yaw)/dt: correlation {np.corrcoef(gz, dyaw)[0, 1]:+.4f}, slope {slope:+.3f} "
                "(+1: body z down, yaw clockwise = FRD/NED)")
    conv.append(f"median accelerometer z {np.median(rec.accel_mps2[:, 2]):+.2f} m/s^2 (FRD specific force at rest: -9.8); "
                f"median |f| {np.median(np.linalg.norm(rec.accel_mps2, axis=1)):.2f} m/s^2")
    p_acc, r_acc = pitch_roll_from_accel(rec.accel_mps2)
    conv.append(f"roll from accelerometer: 1st-99th percentile {np.percentile(r_acc, 1):+.1f}..{np.percentile(r_acc, 99):+.1f} deg; "
                f"VN-100 roll {np.percentile(euler_vn[:, 2], 1):+.1f}..{np.percentile(euler_vn[:, 2], 99):+.1f} deg "
                "(the car's centripetal acceleration tilts the accelerometer's gravity)")

    geo = field(SITE["lat_deg"], SITE["lon_deg"], SITE["alt_km"], SITE["date"], model=SITE["model"])
    H_g, Z_g = float(geo.horizontal_nT) * 1e-5, float(geo.down_nT) * 1e-5
    inc = float(geo.inclination_deg)

    # ---- split in time. The car stands / drives straight until ~66 s and circles afterwards; a fit needs the
    # circles. Calibration window: from the start of turning until the VN-100 yaw has turned 400 deg (a bit more
    # than one circle). Held out: everything else (the straight part before it, the circles after it).
    yaw_un = np.degrees(np.unwrap(np.radians(yaw_vn)))
    i_start = max(int(np.argmax(np.abs(yaw_un - yaw_un[0]) > 45.0)) - int(2.0 / np.median(np.diff(t))), 0)
    i_split = i_start + int(np.argmax(np.abs(yaw_un[i_start:] - yaw_un[i_start]) >= 400.0))
    idx = np.arange(len(rec))
    half = (idx >= i_start) & (idx < i_split)
    ev = ~half
    ev_after = idx >= i_split
    ev_before = idx < i_start
    rec_cal, rec_ev = rec.select(half), rec.select(ev)
    turn = lambda m: float(np.ptp(yaw_un[m]))  # noqa: E731
    split = (f"calibration window: samples {i_start}-{i_split - 1} (t {t[i_start]:.1f}-{t[i_split - 1]:.1f} s, "
             f"VN yaw span {turn(half):.0f} deg); held out: {int(ev.sum())} samples = the straight/standing part "
             f"before it (t < {t[i_start]:.1f} s, span {turn(ev_before):.0f} deg) and the circles after it "
             f"(t >= {t[i_split]:.1f} s, span {turn(ev_after):.0f} deg)")
    cals: dict[str, Calibration | str] = {}
    # the fits' level frame from the fitting part only (as bench_real's car peer): the whole log's quasi-static
    # samples are mostly the held-out standing part before the circles. The heading is scored with the whole log's
    # (as bench_real scores it): a tilt source for the evaluation, not part of any fit
    level_pitch, level_roll, n_fit_static = static_level(rec_cal)
    if n_fit_static == 0:
        raise SystemExit("the calibration window holds no quasi-static sample for a level frame")
    score_pitch, score_roll, n_static = static_level(rec)
    cal_local, info = horizontal_calibration(rec_cal, H_g, Z_g, level_pitch, level_roll)
    cals["horizontal ellipse fit (benchmark-local)"] = cal_local
    # the PRODUCT: compasscal vehicle --method turn-only (no bench: paper and tilt-aware need step 1, a bench
    # rotation of the module off the car, which this log does not have). Site ASSUMED as above.
    from compasscal.core.errors import CompassCalError
    from compasscal.vehicle import run_vehicle
    product_site = dict(lat=SITE["lat_deg"], lon=SITE["lon_deg"], alt_km=SITE["alt_km"], date=SITE["date"],
                        field_model=SITE["model"])
    product_info: dict[str, dict] = {}
    first = idx < i_split
    for label, sel in (("calibration window", half), ("from the start (standing + first circle)", first)):
        for thr in (None, PRODUCT_MAX_HEADING_ERROR_DEG):
            name = (f"compasscal vehicle turn-only (product), {label}, "
                    + ("default --max-heading-error" if thr is None else f"--max-heading-error {thr:g}"))
            try:
                vr = run_vehicle({"turn": rec.select(sel)}, method="turn-only", max_heading_error_deg=thr,
                                 **product_site)
            except CompassCalError as exc:
                cals[name] = f"{type(exc).__name__}: {exc}"
                continue
            cals[name] = vr.calibration
            q = vr.result.quality
            product_info[name] = {"offset": vr.result.offset, "std": vr.result.offset_std, "gravity": q["gravity_mode"],
                                  "reasons": q["gravity_reasons"], "scales": q["horizontal_scales"],
                                  "pred": vr.calibration.quality["predicted_heading_error_deg"],
                                  "frame_n": vr.result.quality["gravity_info"].get("n_level_frame"),
                                  "note": vr.result.quality["gravity_info"].get("level_frame_note")}
    # the same level frame for both fits (the comparison is of the models, not of the frames): the local ellipse in
    # the product's frame, the product in the local fit's static frame (turn_only(level_frame=...))
    window = f"compasscal vehicle turn-only (product), calibration window, --max-heading-error {PRODUCT_MAX_HEADING_ERROR_DEG:g}"
    if isinstance(cals.get(window), Calibration):
        from compasscal.vehicle import methods, steps
        down = np.asarray(cals[window].quality.get("method_level_frame_down"), dtype=float)
        p_, r_ = pitch_roll_from_accel(-down)
        cals["horizontal ellipse fit (benchmark-local), in the product's level frame"] = horizontal_calibration(
            rec_cal, H_g, Z_g, float(p_), float(r_))[0]
        site_ = methods.Site(SITE["lat_deg"], SITE["lon_deg"], SITE["alt_km"], SITE["date"], SITE["model"])
        cals["compasscal turn-only (product), calibration window, in the static level frame"] = methods.turn_only(
            steps.prepare("turn", rec_cal), site_,
            level_frame=(level_from_body_matrix(level_pitch, level_roll)[2], 0.0)).calibration()
    for name in ("paper", "tilt-aware"):
        cals[f"compasscal vehicle {name}"] = ("not applicable: needs step 1 (--bench), a rotation of the module off "
                                              "the car, which this recording does not have")
    try:
        from compasscal.pipeline import calibrate
    except ImportError as exc:
        cals["pipeline auto"] = f"not available ({exc})"
    else:
        for model in ("auto", "minmax"):
            try:
                cals[f"pipeline {model}"] = calibrate(rec_cal, model=model)
            except Exception as exc:  # a refusal is a result here
                cals[f"pipeline {model}"] = f"{type(exc).__name__}: {exc}"

    # ---- heading on every sample (per-sample formulas; the calibration window is then excluded), three tilt sources
    mean_pitch, mean_roll = score_pitch, score_roll
    # the gyro reference is integrated over the whole log (it does not depend on the calibration) and cut per segment
    gyro_ref = gyro_heading(rec.gyro_rad_s, euler_vn[:, 1], euler_vn[:, 2], t)
    segments = {"circles": ev_after, "straight": ev_before}

    def evaluate(h):
        out = {name: stats_vs_reference(h[m], yaw_vn[m]) for name, m in segments.items()}
        out["gyro"] = stats_vs_gyro(h[ev_after], gyro_ref[ev_after], t[ev_after])
        return out

    rows = []
    raw_h = tilt_compensated_heading(rec.mag, mean_pitch, mean_roll).heading_deg
    rows.append(("uncalibrated (raw)", "static level frame (constant)", evaluate(raw_h)))
    extra: list[str] = []
    for name, cal in cals.items():
        if isinstance(cal, str):
            rows.append((name, "-", cal))
            continue
        b = cal.apply(rec.mag)
        variants = {
            "accelerometer per sample": compute_heading(rec, cal, check=False).heading_mag_deg,
            "static level frame (constant)": tilt_compensated_heading(b, mean_pitch, mean_roll).heading_deg,
            "VN-100 pitch/roll": heading_from_rotation(b, q_wxyz).heading_deg,
        }
        if "product" in name:  # the product computes heading in its own level frame: the static one
            variants = {k: v for k, v in variants.items() if k != "VN-100 pitch/roll"}
        for tilt_name, h in variants.items():
            res = evaluate(h)
            if "from the start" in name:
                res["straight_in_sample"] = True
            rows.append((name, tilt_name, res))
        table = compute_heading(rec_ev, cal, lat_deg=SITE["lat_deg"], lon_deg=SITE["lon_deg"], alt_km=SITE["alt_km"],
                                date=SITE["date"], model=SITE["model"])
        extra.append(f"{name}: median field ratio {np.median(table.field_ratio):.3f}, median dip error "
                     f"{np.nanmedian(table.dip_error_deg):+.2f} deg, disturbed {100 * table.disturbed_fraction:.0f} %, "
                     f"unreliable {100 * table.unreliable_fraction:.0f} % (mostly: accelerating); convention warnings: "
                     f"{'; '.join(check_conventions(rec_ev, cal, expected_inclination_deg=inc)) or 'none'}"
                     + (" (this fit's Z offset and scale are assumed from the model and its horizontal scale forced "
                        "to the model's H, so field ratio and dip are not independent evidence here)"
                        if "benchmark-local" in name else ""))

    # ---- diagnostics of the main result (local fit, static level frame, circles): what kind of error remains
    b_main = cal_local.apply(rec.mag)
    h_main = tilt_compensated_heading(b_main, mean_pitch, mean_roll).heading_deg
    diag = harmonics(h_main[ev_after], yaw_vn[ev_after])
    # floor: the same fit made on the evaluated circles themselves (NOT held out; shows what a perfect fit leaves)
    cal_floor, info_floor = horizontal_calibration(rec.select(ev_after), H_g, Z_g, level_pitch, level_roll)
    h_floor = tilt_compensated_heading(cal_floor.apply(rec.mag), mean_pitch, mean_roll).heading_deg
    rows.append(("in-sample floor: local fit on the evaluated circles (not held out)", "static level frame (constant)",
                 evaluate(h_floor)))
    shift = float(np.hypot(*(np.subtract(info_floor["centre_level"], info["centre_level"]))))
    offset_main = stats_vs_reference(h_main[ev_after], yaw_vn[ev_after])["offset"]

    # ---- report
    lines.append("# Heading on the VN-100 car recording (held-out samples) vs the VN-100's own heading\n")
    lines.append("Generated by `benchmarks/eval_vn100_heading.py` (run: `.venv/bin/python benchmarks/eval_vn100_heading.py "
                 "--write benchmarks/results_vn100.md`).\n")
    lines.append("Data: `../shared/data/real/vn100_car_circles_aryaman.csv` (+ `.ref.csv`), VN-100 on a car driven "
                 "in circles, magnetometer in gauss, MIT licence (see ../shared/data/README.md).\n")
    lines.append("## How it was measured\n")
    lines.append(f"- {split}.")
    lines.append("- Heading = compasscal magnetic heading (corrected eq. 3) of the calibrated field; reference = "
                 "VN-100 AHRS yaw (`yaw_deg`, magnetic: the driver logs `$VNYMR` unchanged). Difference wrapped to "
                 "+-180 deg; its circular mean is removed and reported as *offset* (mounting yaw + the VN-100's magnetic "
                 "reference); RMS / p95 / max are of the remainder.")
    lines.append("- Independent check: heading minus the integrated gyro (ZYX Euler rate with the VN-100's pitch/roll), "
                 "offset and linear drift (gyro bias) removed by least squares. The VN-100 yaw is itself "
                 "magnetometer-aided; the gyro is not.")
    lines.append("- Tilt sources: the accelerometer per sample (what `compasscal heading` does), the mean level frame of "
                 f"the recording (constant pitch/roll from the mean specific force of its {n_static} quasi-static samples: "
                 "the car on flat ground; a tilt source for scoring, as bench_real's). The fits' own static level frame "
                 f"is that of the calibration window's {n_fit_static} quasi-static samples (the fitting part only), the VN-100's own pitch/roll (quaternion).")
    lines.append(f"- Local fit: static level frame pitch {info['mean_pitch_deg']:+.2f}, roll {info['mean_roll_deg']:+.2f} deg; "
                 f"horizontal centre ({info['centre_level'][0]:+.4f}, {info['centre_level'][1]:+.4f}) gauss, "
                 f"radii {info['radii'][0]:.4f} / {info['radii'][1]:.4f} gauss (flattening "
                 f"{info['flattening']:.3f}); Z offset {info['z_offset_level']:+.4f} gauss set from the model's "
                 f"vertical field (not observable from a level turn).")
    lines.append(f"- ASSUMED site/date for the model (not in the log): {SITE['lat_deg']} N, {-SITE['lon_deg']} W "
                 f"(Boston), {SITE['date']}, {SITE['model']}: H = {H_g:.4f} gauss, Z = {Z_g:+.4f} gauss, "
                 f"inclination {inc:+.2f} deg, declination {float(geo.declination_deg):+.2f} deg. It affects only "
                 "the local fit's Z offset and scale, not the magnetic heading compared here.\n")
    lines.append("## Conventions checked\n")
    lines.extend(f"- {c}" for c in conv)
    lines.append("- Conclusion: the VN-100's axes are FRD, its yaw is a clockwise NED heading from R = Rz Ry Rx, its "
                 "magnetometer axes are its body axes, and its accelerometer reports specific force: compasscal's "
                 "defaults apply, no --axes needed.\n")
    lines.append("## Results (held-out samples, degrees)\n")
    lines.append("Circles = the held-out circles after the calibration window; straight = the held-out part before it. "
                 "Offset = mean difference (removed); RMS / p95 / max of the remainder.\n")
    lines.append("| calibration | tilt from | circles: offset vs VN | RMS | p95 | max | vs gyro RMS | vs gyro max "
                 "| straight: offset vs VN | RMS | max |")
    lines.append("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, tilt_name, r in rows:
        if isinstance(r, str):
            lines.append(f"| {name} | - | {r} | | | | | | | | |")
            continue
        c, g, st = r["circles"], r["gyro"], r["straight"]
        star = "*" if r.get("straight_in_sample") else ""
        lines.append(f"| {name} | {tilt_name} | {c['offset']:+.2f} | {c['rms']:.2f} | {c['p95']:.2f} | {c['max']:.2f} "
                     f"| {g['rms']:.2f} | {g['max']:.2f} | {st['offset']:+.2f}{star} | {st['rms']:.2f}{star} "
                     f"| {st['max']:.2f}{star} |")
    lines.append("")
    lines.append("\\* not held out: that calibration used the straight/standing part too.\n")
    lines.append("## The product: `compasscal vehicle --method turn-only`\n")
    lines.append("Equivalent command (whole log): `compasscal vehicle --turn "
                 "../shared/data/real/vn100_car_circles_aryaman.csv --units gauss --method turn-only --lat 42.339 "
                 "--lon -71.089 --date 2024-03-01 --field-model igrf14 "
                 "-o cal.json` (site ASSUMED, as above). Here it is run on the calibration samples only (the "
                 "heading rows above use the static level frame for tilt, like the benchmark-local fit; the "
                 "product's own level frame differs from it by ~1 deg in the window, see 'gravity').\n")
    for name, inf in product_info.items():
        lines.append(f"- {name}: offset ({', '.join(f'{v:+.4f}' for v in inf['offset'])}) +- "
                     f"({', '.join(f'{v:.4f}' for v in inf['std'])}) gauss; horizontal scales "
                     f"{inf['scales'][0]:.4f} / {inf['scales'][1]:.4f} gauss per |B|; gravity: {inf['gravity']} "
                     f"({inf['frame_n']} samples; {'; '.join(inf['reasons'])})"
                     + (f"; note: {inf['note']}" if inf['note'] else "")
                     + f"; predicted 1-sigma heading error level {inf['pred']['level']:.2f} deg.")
    for name, cal in cals.items():
        if "product" in name and isinstance(cal, str):
            lines.append(f"- {name}: **refused** -- {cal}")
    lines.append(f"- The product refuses this recording at the default --max-heading-error ({MAX_HEADING_ERROR_DEG:g} "
                 "deg): it predicts "
                 "several degrees of heading error, and the held-out circles confirm that size. Accepted with the "
                 f"threshold raised to {PRODUCT_MAX_HEADING_ERROR_DEG:g} deg, its heading on the held-out circles is "
                 "in the table above next to the benchmark-local fit.\n")
    lines.append("## What it means\n")
    lines.append(f"- **Offset {offset_main:+.1f} deg (~180 deg)** between the magnetometer heading and the VN-100 yaw, "
                 "constant over the held-out circles and the straight part. It is not a mirror (the heading turns with the "
                 "gyro: gyro RMS equals VN RMS), i.e. a 180 deg rotation about z: either the VN-100's own magnetic "
                 "reference/hard-iron state in this car is off by ~180 deg (the car's hard iron, "
                 f"{np.hypot(*info['centre_level']):.3f} gauss horizontally, is larger than the horizontal field "
                 f"inside the car, ~{np.mean(info['radii']):.3f} gauss, so an uncompensated or stale VN-100 "
                 "compensation can point anywhere) or its magnetometer x/y are negated against its body axes. The log "
                 "cannot tell which (no GPS track); compasscal's convention checks cannot see a proper 180 deg rotation "
                 "either (dip and rotation sense are unchanged). Treated as mounting/reference offset, as specified.")
    lines.append(f"- The remaining error on held-out circles (local fit, static level frame) is mostly once per "
                 f"revolution: first harmonic {diag['first_deg']:.1f} deg, second {diag['second_deg']:.1f} deg, "
                 f"{diag['rms_after_deg']:.1f} deg RMS after removing both. That is a hard-iron change: the circle "
                 f"centre fitted on the evaluated circles is {shift * 1e3:.1f} mgauss from the calibration window's "
                 f"({100 * shift / np.mean(info['radii']):.0f} % of the in-car horizontal field), and its radii "
                 f"differ by ~{100 * (np.mean(info_floor['radii']) / np.mean(info['radii']) - 1):.0f} % "
                 "(the car's own field or the lot's field changes between circles).")
    lines.append("- Tilt: per-sample tilt from the accelerometer is much worse on a circling car (centripetal "
                 "acceleration up to ~4 m/s^2 tilts the apparent gravity by ~20 deg, which, with the vertical field, "
                 "becomes tens of degrees of heading); `compute_heading` flags those samples as unreliable (|f| off g "
                 "by > 5 %) but only some of them exceed the threshold. A constant level frame from the "
                 "quasi-static samples is as good as the VN-100's gyro-stabilised pitch/roll here.")
    lines.append("- Level frame, not model: each fit is also run in the other's level frame (rows 'in the product's "
                 "level frame' / 'in the static level frame'). In one frame the local ellipse and turn-only are a "
                 "tenth of a degree apart; the frame moves either by about a degree (a frame error leaks the vertical "
                 "field into the horizontal: tan(I) = 2.3 deg of heading per degree here). This recording cannot say "
                 "which frame is right: the VN-100's yaw is itself magnetometer-based and the static frame ignores "
                 "the car's roll in the circles; turn-only's frame rule is set on simulated drives "
                 "(tests/vehicle/test_level_frame.py), not here.")
    lines.append("- The pipeline (`compasscal.pipeline`, model auto) refuses this yaw-only recording, with its reason; "
                 "that is the correct answer for a 3-D calibration, and the horizontal fit above is the yaw-only "
                 "alternative (the Z offset cannot be determined, see 'compasscal vehicle').\n")
    lines.append("## Indicators on the held-out samples (compute_heading with the assumed site)\n")
    lines.extend(f"- {e}" for e in extra)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        from compasscal.core.atomic import write_text_atomic
        write_text_atomic(args.write, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
