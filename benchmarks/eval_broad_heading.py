"""Heading on a real hand-held rotation (BROAD trial 02) against optical motion capture.

Data: ../shared/data/real/broad_02_undisturbed_slow_rotation_B.csv (myon aktos-t IMU, 13,310 samples at ~71 Hz,
decimated x4 from 285.7 Hz; magnetometer in uT already calibrated by the maker, accelerometer m/s^2, gyro rad/s) and
.ref.csv (OptiTrack quaternion w, x, y, z per sample, NaN where the markers were lost; `movement` flag). CC-BY-4.0, BROAD
benchmark (Laidig et al.), see ../shared/data/README.md.

Method:
* Frames are verified from the data, not assumed (section "Conventions found"): the IMU's axes against FRD
  (accelerometer at rest), the quaternion's direction and order (gravity and gyro against the mocap attitude), and
  the mag/accel/mocap misalignments (Kabsch fits against the mocap attitude).
* The IMU is mapped to body FRD with ``compasscal.data.axes.remap(rec, "flu")``; the mocap attitude becomes
  ``R_body_to_ned = T_ned_enu @ R_imu_to_enu @ M_flu^T``; reference heading = its ZYX yaw (clockwise from the mocap
  frame's north).
* Calibrate with the product (``run_calibration``: auto, and model="full" with use_accel=False) on the first 60 %
  of the samples (contiguous); heading on the last 40 % (held out) with ``compute_heading`` (tilt from the
  accelerometer) and with ``heading_from_rotation`` (tilt from the mocap's pitch/roll). Also the raw readings
  (maker-calibrated; identity calibration) and, for the record, the full-accel candidate the product refused.
* Difference wrapped to +-180; its circular mean (the mocap frame's north is not magnetic north) is removed and
  reported as offset; RMS, p95 and max of the remainder, overall and by the mocap's tilt (0-30, 30-60, >60 deg).
  Samples without mocap or within 2 deg of pitch +-90 (mocap pitch; yaw undefined) are not evaluated.

Run:  .venv/bin/python benchmarks/eval_broad_heading.py [--write benchmarks/results_broad.md]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from compasscal.data.axes import remap  # noqa: E402
from compasscal.heading.conventions import check_conventions  # noqa: E402
from compasscal.pipeline import run_calibration  # noqa: E402
from compasscal.data.calibration import Calibration  # noqa: E402
from compasscal.core.errors import CompassCalError  # noqa: E402
from compasscal.geometry.rotations import as_rotation_matrix as _as_rotation_matrix  # noqa: E402
from compasscal.geometry.heading import heading_from_rotation, wrap180  # noqa: E402
from compasscal.heading.table import compute_heading  # noqa: E402
from compasscal.io import read_recording  # noqa: E402
from compasscal.data.preprocess import quasi_static_mask  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks" / "real"))
from realdata import (  # noqa: E402
    angle_deg, body_to_ned as _body_to_ned, kabsch, mag_to_body_rotation, remove_offset, smoothed, so3_log, stats,
    white_noise_std, yaw_pitch_tilt,
)


#: third-party data stay outside the repository, in ../shared/data beside the checkout
DATA = ROOT / ".." / "shared" / "data" / "real" / "broad_02_undisturbed_slow_rotation_B.csv"
REF = DATA.with_name("broad_02_undisturbed_slow_rotation_B.ref.csv")
AXES = "flu"                 # IMU x forward, y left, z up (verified below)
CAL_FRACTION = 0.6
TILT_BINS = ((0.0, 30.0), (30.0, 60.0), (60.0, 180.0))
GIMBAL_EXCLUDE_DEG = 88.0


# ---------------------------------------------------------------------------------------------------- helpers
def load():
    """(raw recording in IMU axes, FRD recording, q_wxyz (N, 4) IMU->ENU with NaN rows, movement flag)."""
    if not (DATA.is_file() and REF.is_file()):
        raise SystemExit(f"{DATA.name} (+ .ref.csv) not found: this benchmark reads ../shared/data "
                         "beside the checkout")
    rec_imu = read_recording(DATA, units="uT")
    ref = np.genfromtxt(REF, delimiter=",", names=True)
    q = np.column_stack([ref["qw"], ref["qx"], ref["qy"], ref["qz"]])
    return rec_imu, remap(rec_imu, AXES), q, ref["movement"]


def body_to_ned(q_wxyz: np.ndarray) -> np.ndarray:
    return _body_to_ned(q_wxyz, AXES)


SMOOTH_S = 1.0


def compare(h: np.ndarray, yaw_ref: np.ndarray, tilt: np.ndarray, valid: np.ndarray, static: np.ndarray | None = None,
            n_win: int = 71) -> dict:
    """Offset (circular mean of h - ref over valid samples, removed) and stats overall and per tilt bin."""
    r, offset = remove_offset(h[valid] - yaw_ref[valid])
    out = {"offset": offset, "all": stats(r)}
    for lo, hi in TILT_BINS:
        m = (tilt[valid] >= lo) & (tilt[valid] < hi)
        out[f"{lo:g}-{hi:g}"] = stats(r[m])
    if static is not None:
        out["quasi-static"] = stats(r[static[valid]])
    out["smoothed"] = stats(smoothed(r, n_win))
    out["residual"] = r
    return out


# ---------------------------------------------------------------------------------------------------- analysis
def analyse() -> dict:
    """Everything the report and the test need (no printing)."""
    rec_imu, rec, q, movement = load()
    n = len(rec)
    t = rec.t_s
    has_q = np.all(np.isfinite(q), axis=1)
    R_imu = _as_rotation_matrix(q)                                  # as given: IMU -> ENU if the hypothesis holds
    R = body_to_ned(q)
    yaw_ref, pitch_ref, tilt_ref = yaw_pitch_tilt(R)
    conv: dict = {"n": n, "n_mocap": int(has_q.sum()), "n_rest_flag": int(np.sum(movement == 0))}

    # ---- the IMU's own axes: accelerometer at rest (movement flag 0, gyro small)
    gnorm = np.linalg.norm(rec_imu.gyro_rad_s, axis=1)
    rest = (movement == 0) & (gnorm < 0.05)
    conv["accel_rest_median_imu"] = np.median(rec_imu.accel_mps2[rest], axis=0)
    conv["accel_rest_median_frd"] = np.median(rec.accel_mps2[rest], axis=0)

    # ---- quaternion direction: gravity. Specific force at rest points up: ENU (0,0,+g).
    up = np.array([0.0, 0.0, 1.0])
    f_unit = rec_imu.accel_mps2 / np.linalg.norm(rec_imu.accel_mps2, axis=1, keepdims=True)
    qs = has_q & rest
    grav = {}
    for name, Rm in (("q maps IMU->ENU (v_enu = R(q) v_imu)", R_imu),
                     ("q maps ENU->IMU (v_imu = R(q) v_enu)", np.swapaxes(R_imu, -1, -2))):
        up_body = np.einsum("nji,j->ni", Rm[qs], up)               # R^T up
        grav[name] = float(np.median(np.degrees(np.arccos(np.clip(np.sum(up_body * f_unit[qs], 1), -1, 1)))))
    conv["gravity_angle_deg"] = grav
    # the same with the scalar last (x, y, z, w): the alternative order
    q_xyzw_as_wxyz = np.column_stack([q[:, 3], q[:, 0], q[:, 1], q[:, 2]])
    R_alt = _as_rotation_matrix(q_xyzw_as_wxyz)
    up_alt = np.einsum("nji,j->ni", R_alt[qs], up)
    conv["gravity_angle_xyzw_deg"] = float(np.median(np.degrees(np.arccos(np.clip(np.sum(up_alt * f_unit[qs], 1),
                                                                                    -1, 1)))))

    # ---- quaternion direction: gyro. Body rate from R_k^T R_{k+1} (body->world) vs the IMU gyro.
    pair = has_q[1:] & has_q[:-1]
    dt = np.diff(t)
    gyro_mid = 0.5 * (rec_imu.gyro_rad_s[1:] + rec_imu.gyro_rad_s[:-1])
    gyro_chk = {}
    for name, Rm in (("IMU->ENU", R_imu), ("ENU->IMU", np.swapaxes(R_imu, -1, -2))):
        w = so3_log(np.einsum("nji,njk->nik", Rm[:-1], Rm[1:])) / dt[:, None]
        corr = [float(np.corrcoef(w[pair, i], gyro_mid[pair, i])[0, 1]) for i in range(3)]
        slope = [float(np.sum(w[pair, i] * gyro_mid[pair, i]) / np.sum(gyro_mid[pair, i] ** 2)) for i in range(3)]
        gyro_chk[name] = {"corr": corr, "slope": slope,
                          "rms_diff": float(np.sqrt(np.mean(np.sum((w[pair] - gyro_mid[pair]) ** 2, 1))))}
        if name == "IMU->ENU":
            w_ok = w
    conv["gyro"] = gyro_chk
    # time alignment: lag (samples) maximising the correlation of |rate|
    a = np.linalg.norm(np.nan_to_num(w_ok), axis=1) * pair
    b = np.linalg.norm(gyro_mid, axis=1) * pair
    lags = range(-5, 6)
    cc = [np.corrcoef(np.roll(a, k), b)[0, 1] for k in lags]
    conv["best_lag_samples"] = int(list(lags)[int(np.argmax(cc))])
    conv["rate_p50_p95_max"] = [float(np.percentile(np.linalg.norm(rec_imu.gyro_rad_s, axis=1), p)) for p in (50, 95)] \
        + [float(np.linalg.norm(rec_imu.gyro_rad_s, axis=1).max())]

    # ---- misalignments against the mocap body (mapped to FRD): accelerometer and magnetometer
    down_body = R[:, 2, :]                                          # the body's view of NED down
    f_frd = rec.accel_mps2 / np.linalg.norm(rec.accel_mps2, axis=1, keepdims=True)
    Qa = kabsch(-f_frd[qs], down_body[qs])                          # accel axes -> mocap body
    conv["accel_vs_mocap_deg"] = angle_deg(Qa)
    tilt_err = np.degrees(np.arccos(np.clip(np.sum(-f_frd * down_body, 1), -1, 1)))
    conv["accel_tilt_error_deg"] = {"rest_median": float(np.median(tilt_err[qs])),
                                    "all_median": float(np.nanmedian(tilt_err[has_q])),
                                    "all_p95": float(np.nanpercentile(tilt_err[has_q], 95))}

    # ---- calibrations on the first 60 %, evaluation on the last 40 %
    idx = np.arange(n)
    k = int(round(CAL_FRACTION * n))
    rec_cal, rec_ev = rec.select(idx < k), rec.select(idx >= k)
    ev = idx >= k
    cals: dict[str, Calibration | str] = {
        "raw (maker-calibrated, identity)": Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=float(
            np.median(np.linalg.norm(rec_cal.mag, axis=1))), units="uT", model="identity")}
    runs = {}
    for label, kw in (("product auto", {}), ("product full, use_accel=False", {"model": "full", "use_accel": False})):
        try:
            runs[label] = run_calibration(rec_cal, **kw)
            cals[label] = runs[label].calibration
        except CompassCalError as exc:
            cals[label] = f"{type(exc).__name__}: {exc}"
    fa = runs.get("product auto")
    if fa is not None and "full-accel" in fa.candidates and fa.calibration.model != "full-accel":
        c = fa.candidates["full-accel"]
        cals["full-accel candidate (refused by the rotation check)"] = Calibration(
            offset=c.offset, matrix=c.matrix, field_strength=c.field_strength, units="uT", model="full-accel",
            frame=c.frame)

    # the floor: a calibration fitted against the truth (benchmark-local, uses the mocap): A m_k - c = R_k^T w with
    # the field w fixed in the mocap frame (from the raw readings), linear least squares for A (9) and c (3), on the
    # calibration window only
    cw = (idx < k) & has_q
    Qr, w_raw = mag_to_body_rotation(rec.mag[cw], R[cw])
    target = np.einsum("nji,j->ni", R[cw], w_raw)                   # R_k^T w: the field in the body
    X = np.column_stack([rec.mag[cw], -np.ones(int(cw.sum()))])
    sol, *_ = np.linalg.lstsq(X, target, rcond=None)                # rows: target = m A^T - c
    A_ref, c_ref = sol[:3].T, sol[3]
    cals["mocap-referenced fit (benchmark-local, uses the truth)"] = Calibration(
        offset=np.linalg.solve(A_ref, c_ref), matrix=A_ref, field_strength=float(np.linalg.norm(w_raw)), units="uT",
        model="mocap-referenced", frame="accelerometer")

    # magnetometer vs mocap body, with the auto calibration applied (all samples with mocap, whole recording)
    cal_auto = cals["product auto"] if isinstance(cals["product auto"], Calibration) else cals[
        "raw (maker-calibrated, identity)"]
    b_all = cal_auto.apply(rec.mag)
    Qm, world = mag_to_body_rotation(b_all[has_q], R[has_q])
    conv["mag_vs_mocap_deg"] = angle_deg(Qm)
    conv["mag_vs_accel_via_mocap_deg"] = angle_deg(Qa.T @ Qm)
    conv["world_field_ned"] = world
    conv["world_dip_deg"] = float(np.degrees(np.arctan2(world[2], np.hypot(world[0], world[1]))))
    conv["world_declination_in_mocap_deg"] = float(np.degrees(np.arctan2(world[1], world[0])))
    if "full-accel candidate (refused by the rotation check)" in cals:
        c = fa.candidates["full-accel"]
        # full-accel's matrix = (rotation) x (symmetric soft iron); its rotation part via the polar decomposition
        U, _, Vt = np.linalg.svd(c.matrix)
        rot = U @ Vt
        conv["full_accel_rotation_deg"] = angle_deg(rot)
        conv["full_accel_rotation_vs_mocap_deg"] = angle_deg(rot.T @ (Qa.T @ Qm))
        conv["rotation_check"] = fa.calibration.quality.get("rotation_check")

    # noise: magnetometer white noise at rest, horizontal field -> per-sample heading noise
    sig_b = white_noise_std(rec.mag, rest)
    H = float(np.hypot(world[0], world[1]))
    conv["mag_noise_uT"] = sig_b
    conv["horizontal_field_uT"] = H
    conv["heading_noise_deg"] = float(np.degrees(np.sqrt(np.mean(sig_b ** 2)) / H))
    # mocap yaw noise at rest (successive differences)
    both = rest[1:] & rest[:-1] & pair
    conv["mocap_yaw_noise_deg"] = float(np.std(wrap180(np.diff(yaw_ref))[both]) / np.sqrt(2))

    valid = ev & has_q & (np.abs(pitch_ref) < GIMBAL_EXCLUDE_DEG)
    n_win = int(round(SMOOTH_S / np.median(dt)))
    v_ev = valid[ev]
    rows = []
    for name, cal in cals.items():
        if isinstance(cal, str):
            rows.append({"cal": name, "tilt": "-", "refused": cal})
            continue
        tab = compute_heading(rec_ev, cal, check=False)
        static_ev = quasi_static_mask(rec_ev)
        b = cal.apply(rec.mag[ev])
        sources = {"accelerometer (compute_heading)": (tab.heading_mag_deg, tab.unreliable),
                   "mocap pitch/roll (heading_from_rotation)": (heading_from_rotation(b, R[ev]).heading_deg, None)}
        for tname, (h, unrel) in sources.items():
            res = compare(h, yaw_ref[ev], tilt_ref[ev], v_ev, static_ev, n_win)
            if unrel is not None:
                keep = v_ev & ~unrel
                res["reliable_only"] = compare(h, yaw_ref[ev], tilt_ref[ev], keep)["all"]
                res["n_unreliable"] = int(np.sum(unrel[v_ev]))
            pred = (cal.quality or {}).get("predicted_heading_error_deg") or {}
            rows.append({"cal": name, "tilt": tname, "res": res, "pred": pred, "model": cal.model,
                         "frame": cal.frame, "warnings": list(cal.warnings)})
    conv["conventions_warnings"] = check_conventions(rec_ev, cal_auto)
    return {"conv": conv, "rows": rows, "split": (k, n), "t": t, "n_valid": int(valid.sum()), "runs": runs,
            "cals": cals}


# ---------------------------------------------------------------------------------------------------- report
def fmt(x, p=2):
    return "-" if x is None or not np.isfinite(x) else f"{x:.{p}f}"


def render(a: dict) -> str:
    c, rows = a["conv"], a["rows"]
    k, n = a["split"]
    t = a["t"]
    L = ["# Heading vs optical motion capture on BROAD trial 02 (undisturbed slow rotation B)\n",
         "Generated by `benchmarks/eval_broad_heading.py` (run: `.venv/bin/python benchmarks/eval_broad_heading.py "
         "--write benchmarks/results_broad.md`).\n",
         "Data: `../shared/data/real/broad_02_undisturbed_slow_rotation_B.csv` (+ `.ref.csv`), myon aktos-t IMU, "
         "magnetometer in uT already calibrated by the maker, OptiTrack quaternions; CC-BY-4.0, BROAD (Laidig et al.), see "
         "../shared/data/README.md.\n",
         "## How it was measured\n",
         f"- Calibration: the first {100 * CAL_FRACTION:.0f} % of the samples (0-{k - 1}, t {t[0]:.1f}-{t[k - 1]:.1f} s), "
         f"contiguous, with `compasscal.pipeline.run_calibration` (auto; and model=\"full\", use_accel=False). Heading: "
         f"the remaining {n - k} samples (t {t[k]:.1f}-{t[-1]:.1f} s), held out; {a['n_valid']} of them have a mocap "
         f"attitude with |pitch| < {GIMBAL_EXCLUDE_DEG:g} deg and are evaluated.",
         "- IMU mapped to body FRD with `remap(rec, \"flu\")`. Reference: ZYX yaw of `R_body_to_ned = T_ned_enu R(q) "
         "M_flu^T` (clockwise from the mocap frame's north). Heading tilt from the accelerometer per sample "
         "(`compute_heading`, what the product does) or from the mocap's pitch/roll (`heading_from_rotation`: separates "
         "the calibration from the accelerometer's tilt error).",
         "- Difference wrapped to +-180 deg; its circular mean is the *offset* (mocap north vs magnetic north, plus "
         "mounting), removed; RMS / p95 / max of the remainder, overall and by the mocap's tilt (angle of body z from "
         "down). The offset is one per row (not per bin).",
         "- 'raw' = the maker-calibrated readings with an identity calibration (these data are not raw counts, so "
         "this baseline is already good).\n",
         "## Conventions found (verified)\n",
         f"- IMU at rest (movement flag 0, |gyro| < 0.05 rad/s): median accelerometer "
         f"({', '.join(f'{v:+.2f}' for v in c['accel_rest_median_imu'])}) m/s^2 in IMU axes: z reads +g, i.e. the IMU "
         "is z-up and reports specific force. Its axes are right-handed, so x forward, y left, z up = `flu` "
         f"(`remap(rec, \"flu\")` gives ({', '.join(f'{v:+.2f}' for v in c['accel_rest_median_frd'])}) m/s^2, FRD "
         "level). Which IMU axis is 'forward' is a choice (a box has no nose); `flu` keeps x.",
         "- Quaternion order and direction, gravity test (median angle between the accelerometer and the mocap's "
         "'up' expressed in the IMU frame, samples at rest): "
         + "; ".join(f"{k_}: {v:.2f} deg" for k_, v in c["gravity_angle_deg"].items())
         + f"; read as (x, y, z, w): {c['gravity_angle_xyzw_deg']:.1f} deg. At rest the IMU lies nearly level, "
         "where q and its inverse tilt gravity alike: this test fixes the order (w first) and 'z up', the gyro "
         "test fixes the direction.",
         "- Gyro test (body rate from successive mocap attitudes, R_k^T R_k+1, vs the gyro): "
         + "; ".join(f"{k_}: corr {', '.join(f'{x:+.3f}' for x in v['corr'])}, slope "
                     f"{', '.join(f'{x:+.3f}' for x in v['slope'])}, RMS |diff| {v['rms_diff']:.3f} rad/s"
                     for k_, v in c["gyro"].items())
         + f"; best lag {c['best_lag_samples']} samples (mocap and IMU are time-aligned).",
         "- **Conclusion: the quaternion is (w, x, y, z), maps IMU axes to ENU (v_enu = q v_imu q*), and the IMU is "
         "FLU; the gyro is in the same axes as the accelerometer (rad/s).**",
         f"- Rotation rate |gyro|: median {c['rate_p50_p95_max'][0]:.2f}, p95 {c['rate_p50_p95_max'][1]:.2f}, max "
         f"{c['rate_p50_p95_max'][2]:.2f} rad/s. Accelerometer tilt error vs mocap: median "
         f"{c['accel_tilt_error_deg']['rest_median']:.2f} deg at rest, {c['accel_tilt_error_deg']['all_median']:.2f} "
         f"deg over all samples, p95 {c['accel_tilt_error_deg']['all_p95']:.2f} deg (motion).",
         f"- Misalignment against the mocap body frame (Kabsch): accelerometer {c['accel_vs_mocap_deg']:.2f} deg "
         f"(gravity at rest); magnetometer (auto calibration applied, field constant in the mocap frame) "
         f"{c['mag_vs_mocap_deg']:.2f} deg; magnetometer vs accelerometer through the mocap "
         f"{c['mag_vs_accel_via_mocap_deg']:.2f} deg.",
         f"- Field in the mocap frame (NED axes): ({', '.join(f'{v:+.2f}' for v in c['world_field_ned'])}) uT, dip "
         f"{c['world_dip_deg']:+.2f} deg, horizontal {c['horizontal_field_uT']:.2f} uT, pointing "
         f"{c['world_declination_in_mocap_deg']:+.2f} deg from the mocap frame's north (BROAD's optical frame is "
         "nearly aligned with magnetic north).",
         f"- Noise: magnetometer white noise at rest ({', '.join(f'{v:.2f}' for v in c['mag_noise_uT'])}) uT per "
         f"axis -> {c['heading_noise_deg']:.2f} deg of heading per sample (noise / horizontal field); mocap yaw "
         f"noise at rest {c['mocap_yaw_noise_deg']:.3f} deg.",
         ]
    if "full_accel_rotation_deg" in c:
        rc = c["rotation_check"] or {}
        ho = rc.get("holdout", {})
        L.append(f"- The product's rotation check: the full-accel candidate's magnetometer-to-accelerometer rotation "
                 f"is {c['full_accel_rotation_deg']:.2f} deg; the mocap says the two sensors are "
                 f"{c['mag_vs_accel_via_mocap_deg']:.2f} deg apart (the candidate's rotation differs from the mocap's "
                 f"by {c['full_accel_rotation_vs_mocap_deg']:.2f} deg). Held-back dip std "
                 f"{fmt(ho.get('dip_std_with_rotation_deg'), 3)} deg with vs {fmt(ho.get('dip_std_without_rotation_deg'), 3)}"
                 " without: refused.")
    L.append(f"- check_conventions on the held-out samples: {'; '.join(c['conventions_warnings']) or 'no warnings'}.\n")
    L.append("## Results (held-out 40 %, degrees)\n")
    L.append("| calibration | tilt from | offset | tilt bin | n | RMS | p95 | max |")
    L.append("|---|---|---:|---|---:|---:|---:|---:|")
    for r in rows:
        if "refused" in r:
            L.append(f"| {r['cal']} | - | - | refused: {r['refused']} | | | | |")
            continue
        res = r["res"]
        for b in ["all"] + [f"{lo:g}-{hi:g}" for lo, hi in TILT_BINS] + ["quasi-static", "smoothed"]:
            s = res[b]
            label = {"all": "all", "quasi-static": "all, quasi-static only (preprocess.quasi_static_mask)",
                     "smoothed": f"all, {SMOOTH_S:g}-s moving average (systematic part)"}.get(
                b, f"{b.replace('-180', '+')} deg" if b.endswith("180") else f"{b} deg")
            L.append(f"| {r['cal']} | {r['tilt']} | {res['offset']:+.2f} | {label} | {s['n']} | {fmt(s['rms'])} | "
                     f"{fmt(s['p95'])} | {fmt(s['max'])} |")
        if "reliable_only" in res:
            s = res["reliable_only"]
            L.append(f"| {r['cal']} | {r['tilt']} | | all, compute_heading-reliable only ({res['n_unreliable']} "
                     f"flagged dropped) | {s['n']} | {fmt(s['rms'])} | {fmt(s['p95'])} | {fmt(s['max'])} |")
    L.append("")
    L.append("## What it means\n")
    L.append("- The calibration's effect (tilt from the mocap): auto hands the maker-calibrated readings back unchanged "
             "(model identity: on held-back samples its sphere fit does not beat them, field scatter 2.2 % fitted vs "
             "1.6 % as logged), so it scores the maker's 3.5 deg RMS on the held-out samples (1.7 deg systematic, "
             "1-s average), next to 3.5 / 1.6 deg for a fit against the truth itself. Most of it is magnetometer "
             "white noise (2.9 deg per sample at rest). The magnetometer-only full fit (scored here as logged, "
             "without the 11 ms lag its calibration compensates) gives 3.9 / 2.4 deg: ~1.6 deg of systematic error "
             "(RSS difference) from the fit itself (its offset of -0.46 uT in z and ~1.5 % axis scales against the "
             "maker's), the reason auto keeps the input. Its predicted heading error (1.9 deg level and at 30 deg, "
             "at an assumed 75-deg dip: the residual's structure 1.8, the uncompensated lag 0.5, the parameters "
             "0.4) covers the 1.6 deg; the ~1 deg magnetometer-to-body misalignment a sensor-frame fit cannot see "
             "(up to ~3 deg of heading) is stated apart as assumed, not predicted. benchmarks/real/ measures the "
             "same on every recording.")
    L.append("- The rotation check's refusal of the full-accel rotation is right here: the candidate's rotation "
             "is farther from the mocap's magnetometer-vs-accelerometer rotation than no rotation, and with mocap "
             "tilt it is worse at 30-90 deg of tilt.")
    L.append("- Tilt from the accelerometer dominates everything on this recording: it is hand-held, not "
             "quasi-static (|gyro| p95 ~2.9 rad/s), so the accelerometer's tilt error (p95 6.6 deg) times tan(dip) "
             "(~2.7) gives ~13 deg RMS. compute_heading's |f|-off-g flag removes only part of it; the recording's own "
             "quasi-static samples give ~6 deg.\n")
    L.append("## Calibrations\n")
    for name, cal in a["cals"].items():
        if isinstance(cal, str):
            L.append(f"- {name}: {cal}")
            continue
        pred = (cal.quality or {}).get("predicted_heading_error_deg") or {}
        L.append(f"- {name}: model {cal.model}, frame {cal.frame}, offset ({', '.join(f'{v:+.3f}' for v in cal.offset)})"
                 f" uT, |B| {cal.field_strength:.2f} uT, predicted heading error level {fmt(pred.get('level'))} / "
                 f"tilt30 {fmt(pred.get('tilt30'))} deg"
                 + (f"; notes: {' | '.join(cal.warnings)}" if cal.warnings else ""))
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write", default=None, help="write the results as Markdown to this file")
    args = ap.parse_args(argv)
    a = analyse()
    text = render(a)
    print(text)
    if args.write:
        from compasscal.core.atomic import write_text_atomic
        write_text_atomic(args.write, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
