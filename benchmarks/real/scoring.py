"""One scoring for every method on the real recordings (issue 20): the methods, the measured lag, the scores, the split.

Every method -- compasscal (auto and each model), the recording as logged, the peers in ``benchmarks/peers/`` -- is
fitted on the same fitting part and scored on the same held-back samples with the same reference and the same
sample selection. Two treatments of the magnetometer's lag behind the gyro (and the optical attitude):

* headline, "as the firmware applies it": no lag for anyone. ArduPilot has no parameter for a magnetometer lag, so
  an ArduPilot vehicle never gets one; a lag a calibration measured for itself (``quality["mag_lag_s"]``) is not
  applied either. (compasscal's PX4 export writes a lag measured on a vehicle log as EKF2_MAG_DELAY, with which the EKF fuses each
  reading against the attitude that much earlier; for a recording that is no vehicle log, as here, it only suggests
  it in a comment (``compasscal.export.lag``). Where a PX4 user sets it, the "lag removed" table below is closer.)
* "auto" is the calibration as ``export --rotation custom`` writes it (the whole fitted rotation, as CUST_ROTn /
  custom angles); "auto, default export" is what the default ``--rotation auto`` (``enum`` here) writes: the nearest orientation
  entry (COMPASS_ORIENT / CAL_MAGn_ROT) with the rest of the rotation dropped, or the export's refusal when dropping
  it, with the calibration's own predicted error (in quadrature, ``export.rotation.written_error``), is more heading
  error than ``ExportOptions().max_heading_error_deg``.
* lag removed: every method's held-back magnetometer resampled by *one* lag per recording, measured on the fitting
  part (``compasscal.estimators.timing.kinematic_lag_s``) with a method-independent field (the plain ellipsoid's,
  else the 2-D ellipse's, else as logged). The difference is what the unexported lag costs.
"""

from __future__ import annotations

import math
import dataclasses
import sys
import tomllib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from compasscal import run_calibration  # noqa: E402
from compasscal.data.calibration import Calibration  # noqa: E402
from compasscal.core.errors import CompassCalError  # noqa: E402
from compasscal.quality.figures import judged_heading_error_deg  # noqa: E402
from compasscal.core.units import unit_to_ut  # noqa: E402
from compasscal.export.options import ExportOptions  # noqa: E402
from compasscal.export.form import autopilot_form  # noqa: E402
from compasscal.export.ardupilot import custom_param_text  # noqa: E402
from compasscal.export.rotation import RotationLossError  # noqa: E402
from compasscal.estimators.timing import kinematic_lag_s  # noqa: E402
from compasscal.geometry.heading import heading_from_rotation, tilt_compensated_heading  # noqa: E402
from compasscal.data.preprocess import quasi_static_mask  # noqa: E402
from compasscal.geometry.attitude import level_frame_from_down, tilt_deg_about  # noqa: E402
from compasscal.geometry.heading import level_from_body_matrix, pitch_roll_from_accel  # noqa: E402
from compasscal.estimators.gravity import prepare  # noqa: E402
from compasscal.vehicle import run_vehicle  # noqa: E402
from compasscal.vehicle.methods import Site, turn_only  # noqa: E402
from peers.ellipse2d import horizontal_calibration  # noqa: E402
from peers.ellipsoid import fit_ellipsoid_algebraic  # noqa: E402
from peers.fang import fit_fang  # noqa: E402
from peers.fang_joint import fit_fang_joint  # noqa: E402

from realdata import (LEVEL_ACCEL_SHARE, LEVEL_STILL_RAD_S, binned_means, dip_deg, floor_removed_rms,  # noqa: E402
                      remove_offset, static_level, stats)

MANIFEST = HERE / "manifest.toml"
SYSTEMATIC_BIN_S = 1.0
#: compasscal: auto and each model, as a user would ask for them
MODELS = ("sphere", "axis", "full", "full-accel")
#: auto as the default export writes it (``--rotation auto``, ``enum`` here: the nearest orientation entry, the rest dropped)
DEFAULT_EXPORT = "auto, default export"
#: the peers and the baseline (target (b): auto <= the best of these + TOLERANCE_DEG)
FANG_JOINT = "Fang 2011 + alignment"
#: the 2-D ellipse as a user without compasscal runs it: in the level frame of the fitting part's still samples
#: (``still_frame``); "2-D ellipse" is the same model in turn-only's frame. Both are peers, so (b) is judged against
#: the better of the two (referee finding F1: the own-frame peer had been dropped from (b) after the car was scored)
ELLIPSE_OWN_FRAME = "2-D ellipse (own frame)"
PEERS = ("as logged", "plain ellipsoid", "Fang 2011", FANG_JOINT, "2-D ellipse", ELLIPSE_OWN_FRAME)
METHODS = ("auto", DEFAULT_EXPORT) + MODELS + PEERS + ("turn-only",)
#: what a user gets from compasscal per kind of recording: ``compasscal calibrate`` (auto), on a ground vehicle
#: ``compasscal vehicle`` (turn-only: calibrate refuses a yaw-only turn and names it); target (b) judges this one
AUTO_FOR_KIND = {"car": "turn-only"}
#: car: VN-100 on a car; site assumed (not in the log, see eval_vn100_heading.py) for the field model
CAR_SITE = {"lat": 42.339, "lon": -71.089, "date": "2024-03-01", "field_model": "igrf14"}
#: turn-only refuses the car at the default --max-heading-error (it predicts several degrees); scored accepted here
TURN_ONLY_MAX_ERROR_DEG = 20.0
#: a level frame from still accelerometer samples is not trusted to better than a MEMS accelerometer's calibration
ACCEL_FRAME_MIN_STD_DEG = 0.2
#: the dip angle's scatter scores a full-sphere set only over at least this many quasi-static held-back samples (the
#: standard deviation of n samples is uncertain by ~1/sqrt(2(n-1)): 24 % at 10); with fewer, the field scatter over
#: every held-back sample scores it. Was 3: magcal_fixture_bh's (b) was decided on 4 samples (referee finding F4)
MIN_DIP_SAMPLES = 10


def load_manifest(path: Path = MANIFEST) -> dict[str, str]:
    """Recording or log name -> "tuning" | "judging" (benchmarks/real/manifest.toml)."""
    with open(path, "rb") as fh:
        m = tomllib.load(fh)
    out = {}
    for section in ("recordings", "flight_logs"):
        for which in ("tuning", "judging"):
            for name in m[section][which]:
                out[name] = which
    return out


def set_of(case_name: str, manifest: dict[str, str]) -> str:
    """The manifest set of a benchmark case ("broad_33 magnet phase" belongs with broad_33, "vn100 car" = vn100_car)."""
    base = case_name.split(" ")[0]
    base = {"vn100": "vn100_car"}.get(base, base)
    if base not in manifest:
        raise KeyError(f"{case_name}: not in {MANIFEST.name}; add it to tuning or judging before scoring it")
    return manifest[base]


def identity(rec) -> Calibration:
    return Calibration(offset=np.zeros(3), matrix=np.eye(3), units=rec.units, model="identity",
                       field_strength=float(np.median(np.linalg.norm(rec.mag, axis=1))))


def _try(fn, *errors):
    try:
        return fn()
    except errors as exc:
        return f"{type(exc).__name__}: {exc}"


def as_default_export(cal: Calibration) -> Calibration | str:
    """``cal`` as the firmware applies the default export (``--rotation auto``, ``enum`` here): the exporter's own form
    (``export.form.autopilot_form``), W = R S becoming E S with E the nearest orientation entry, in the
    calibration's frame and scale; or the export's refusal (``RotationLossError``) where dropping R - E, with the
    calibration's own predicted error (``export.rotation.written_error``), is more heading error than its limit, and then only ``--rotation custom`` (the "auto" column) writes the calibration."""
    # raw counts (some recordings are normalised, no LSB per gauss would pass the exporter's range check): the
    # form is taken as if the unit were uT; the scale is divided out below, the rotation plan does not see it
    as_ut = cal if unit_to_ut(cal.units) is not None else dataclasses.replace(cal, units="uT")
    try:
        form = autopilot_form(as_ut, "uT", None, label="ArduPilot", correction_frame="sensor",
                              custom_param=custom_param_text(1),
                              options=ExportOptions())
    except RotationLossError as err:
        return f"RotationLossError: refused (rotation loss): {err}"
    return dataclasses.replace(cal, offset=form.offset / form.unit_factor,
                               matrix=form.rotation.matrix @ form.matrix / form.output_scale, covariance=None)


def calibrations(case) -> dict[str, Calibration | str]:
    """Each method's calibration on the fitting part, or why it has none ("FitRefused: ...", "failed: ...")."""
    out: dict[str, Calibration | str] = {}
    out["auto"] = _try(lambda: run_calibration(case.fit).calibration, CompassCalError)
    if isinstance(out["auto"], Calibration):
        out[DEFAULT_EXPORT] = as_default_export(out["auto"])
    for model in MODELS:
        if model == "full-accel" and case.fit.accel_mps2 is None:
            continue
        out[model] = _try(lambda: run_calibration(case.fit, model=model).calibration, CompassCalError)
    out["as logged"] = identity(case.fit)
    for name, fn in (("plain ellipsoid", fit_ellipsoid_algebraic), ("Fang 2011", fit_fang)):
        out[name] = _try(lambda: fn(case.fit.mag, case.fit.units), ValueError, np.linalg.LinAlgError)
    if case.fit.accel_mps2 is not None:
        # Fang's ellipsoid, then the rotation into the accelerometer's axes from the fitting part's quasi-static
        # samples (``quasi_static_mask``, the selection ``score`` reads the dip angle on)
        out[FANG_JOINT] = _try(lambda: fit_fang_joint(case.fit), ValueError, np.linalg.LinAlgError)
    if case.kind == "car":
        out.update(car_calibrations(case))
    for k, v in out.items():
        if isinstance(v, str) and not v.startswith(("FitRefused", "InputError", "RotationLossError")) \
                and "Error" in v.split(":")[0]:
            out[k] = "failed: " + v.split(": ", 1)[-1]
    return out


def auto_name(case) -> str:
    """The column that is compasscal's answer for this recording (``AUTO_FOR_KIND``, else "auto")."""
    return AUTO_FOR_KIND.get(case.kind, "auto")


# ---------------------------------------------------------------------------------------------- the car's level frame
def car_field_gauss() -> tuple[float, float]:
    """(H, Z) of the field model at CAR_SITE, in gauss (the car recording's units)."""
    from compasscal.geomag import field as geo_field
    s = CAR_SITE
    g = geo_field(s["lat"], s["lon"], 0.01, s["date"], model=s["field_model"])
    return float(g.horizontal_nT) * 1e-5, float(g.down_nT) * 1e-5


def pitch_roll_of(down: np.ndarray) -> tuple[float, float]:
    p, r = pitch_roll_from_accel(-np.asarray(down, dtype=float))
    return float(p), float(r)


def still_frame(rec) -> tuple[np.ndarray, float, int]:
    """The level frame a user without compasscal takes: the mean gravity of the still samples (``static_level``);
    its 1-sigma the samples' tilt spread over sqrt(n), at least ACCEL_FRAME_MIN_STD_DEG (rad); and n."""
    pitch, roll, n = static_level(rec)
    down = level_from_body_matrix(pitch, roll)[2]
    f = rec.accel_mps2
    still = (np.linalg.norm(rec.gyro_rad_s, axis=1) < LEVEL_STILL_RAD_S) & \
        (np.abs(np.linalg.norm(f, axis=1) / np.median(np.linalg.norm(f, axis=1)) - 1) < LEVEL_ACCEL_SHARE)
    tilt = np.radians(tilt_deg_about(-f[still] / np.linalg.norm(f[still], axis=1)[:, None], down))
    std = max(float(np.sqrt(np.mean(tilt ** 2)) / math.sqrt(max(n, 1))), math.radians(ACCEL_FRAME_MIN_STD_DEG))
    return down, std, n


def car_calibrations(case) -> dict[str, Calibration | str]:
    """The car's turn-only (``compasscal vehicle --method turn-only``, as a user runs it) and the 2-D ellipse peer,
    fitted in the same level frame: the one turn-only takes from the fitting part (the gyro's rotation axis; the rule
    is set on simulated drives, tests/vehicle/test_level_frame.py), so that the two differ by their model alone; and
    the 2-D ellipse in its own frame (``ELLIPSE_OWN_FRAME``), as a user without compasscal runs it: (b) is judged
    against the better of the two. ``car_frame_rows`` shows both methods in every frame a user could take."""
    out: dict[str, Calibration | str] = {}
    H, Z = car_field_gauss()
    try:
        vr = run_vehicle({"turn": case.fit}, method="turn-only", max_heading_error_deg=TURN_ONLY_MAX_ERROR_DEG,
                         **CAR_SITE)
    except CompassCalError as exc:
        out["turn-only"] = f"{type(exc).__name__}: {exc}"
        down = still_frame(case.fit)[0]
    else:
        out["turn-only"], down = vr.calibration, vr.result.quality["level_frame_down"]
    out["2-D ellipse"] = _try(lambda: horizontal_calibration(case.fit, H, Z, *pitch_roll_of(down))[0], RuntimeError)
    own = still_frame(case.fit)[0]
    out[ELLIPSE_OWN_FRAME] = _try(lambda: horizontal_calibration(case.fit, H, Z, *pitch_roll_of(own))[0], RuntimeError)
    return out


def _in_frame(case, method: str, down: np.ndarray) -> Calibration:
    if method == "2-D ellipse":
        H, Z = car_field_gauss()
        return horizontal_calibration(case.fit, H, Z, *pitch_roll_of(down))[0]
    site = Site(CAR_SITE["lat"], CAR_SITE["lon"], 0.01, CAR_SITE["date"], CAR_SITE["field_model"])
    return turn_only(prepare("turn", case.fit), site, level_frame=(down, 0.0)).calibration()


def car_frames(case, cals: dict) -> dict[str, tuple[np.ndarray, float, str]]:
    """Level frames of the car: name -> (down in body axes, 1-sigma rad, where it comes from)."""
    frames = {}
    turn = cals.get("turn-only")
    if isinstance(turn, Calibration):
        info, down = turn.quality.get("method_gravity_info"), turn.quality.get("method_level_frame_down")
        if down is not None and info is not None:
            frames["turn-only's (gyro rotation axis, fitting part)"] = (
                np.asarray(down, dtype=float), math.radians(info.get("level_frame_std_deg", float("nan"))),
                str(info.get("level_frame_source", "")))
    d, std, n = still_frame(case.fit)
    frames["still samples of the fitting part"] = (d, std, f"{n} samples")
    d, std, n = still_frame(case.truth["whole"])
    frames["still samples of the whole log (the scoring's)"] = (d, std, f"{n} samples, held-back part included")
    return frames


def car_frame_rows(case, cals: dict) -> list[str]:
    """Turn-only and the 2-D ellipse fitted in each level frame, scored the same way; the frame's 1-sigma and what
    it costs in heading: the largest change of either method's held-back RMS with the frame tilted by +-1 sigma
    about either horizontal axis, and tan(I) x sigma (a frame error leaks the vertical field into the horizontal)."""
    from compasscal.vehicle.turn_only import _rotate_frame
    incl = math.degrees(math.atan2(*reversed(car_field_gauss())))
    L = ["| level frame | source | 1-sigma (deg) | from the scoring's frame (deg) | turn-only | 2-D ellipse | heading "
         "cost of +-1 sigma (deg, measured) | tan(I) x sigma (deg) |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    scoring_down = level_from_body_matrix(case.truth["pitch"], case.truth["roll"])
    for name, (down, std, src) in car_frames(case, cals).items():
        apart = float(tilt_deg_about(np.asarray(down)[None, :], scoring_down[2])[0])
        got, cost = {}, 0.0
        for m in ("turn-only", "2-D ellipse"):
            got[m] = score(case, _in_frame(case, m, down))["rms"]
            frame = level_frame_from_down(down)
            for ax, ay in ((std, 0.0), (-std, 0.0), (0.0, std), (0.0, -std)):
                tilted = _rotate_frame(frame, ax, ay)[2]
                cost = max(cost, abs(score(case, _in_frame(case, m, tilted))["rms"] - got[m]))
        L.append(f"| {name} | {src} | {math.degrees(std):.2f} | {apart:.2f} | {got['turn-only']:.2f} | "
                 f"{got['2-D ellipse']:.2f} | "
                 f"{cost:.2f} | {math.tan(math.radians(incl)) * math.degrees(std):.2f} |")
    return L


def measured_lag_s(case, cals: dict) -> float:
    """One lag per recording, on the fitting part, from a method-independent field; NaN without a gyro."""
    if case.fit.gyro_rad_s is None or case.fit.t_s is None:
        return float("nan")
    ref = next(cals[m] for m in ("plain ellipsoid", "2-D ellipse", "as logged")
               if isinstance(cals.get(m), Calibration))
    return float(kinematic_lag_s(ref.apply(case.fit.mag), case.fit.gyro_rad_s, case.fit.t_s))


def delayed(t: np.ndarray, mag: np.ndarray, lag_s: float) -> np.ndarray:
    """The field at the attitude's instant: the magnetometer resampled by ``lag_s`` (< 0: it lags)."""
    return np.column_stack([np.interp(t - lag_s, t, mag[:, i]) for i in range(3)])


def heading_rate_deg_s(case) -> np.ndarray:
    """|d heading / dt| of the reference over the held-back part (deg/s)."""
    yaw = np.degrees(np.unwrap(np.radians(np.nan_to_num(case.truth["yaw"]))))
    return np.abs(np.gradient(yaw, case.score.t_s))


def score(case, cal: Calibration, lag_s: float = 0.0) -> dict:
    """Held-back scores of one calibration; ``lag_s``: the lag removed from the magnetometer (0: as applied).

    Heading sets: ``rms``/``p95`` per sample; ``realised`` (target (c)) the per-sample error with only its white
    sample noise removed, sqrt(rms^2 - floor^2) with ``floor`` the white noise's std measured on the held-back error
    itself from successive differences (``realdata.floor_removed_rms``). What realised contains: the calibration's
    error, and everything else that persists from one sample to the next however fast it changes -- the unexported
    lag's back-and-forth (the headline applies none; the prediction has a lag term for it), attitude-dependent error
    during fast rotation, the reference's own error, coloured sensor noise. ``realised_1s``: the RMS of 1-s bin means
    (the former definition), which also averages away whatever changes within a second."""
    mag = case.score.mag if not lag_s else delayed(case.score.t_s, case.score.mag, lag_s)
    b = cal.apply(mag)
    if case.kind == "scatter":
        norm = np.linalg.norm(b, axis=1)
        out = {"scatter_pct": float(100 * np.std(norm) / np.mean(norm)), "dip_std": float("nan")}
        if case.score.accel_mps2 is not None:
            static = quasi_static_mask(case.score)
            if static.sum() >= MIN_DIP_SAMPLES:
                out["dip_std"] = float(np.std(dip_deg(b[static], case.score.accel_mps2[static])))
        out["rms"] = out["dip_std"] if np.isfinite(out["dip_std"]) else math.degrees(out["scatter_pct"] / 100)
        return out
    if case.kind == "optical":
        h = heading_from_rotation(b, case.truth["R"]).heading_deg
    else:
        h = tilt_compensated_heading(b, case.truth["pitch"], case.truth["roll"]).heading_deg
    v = case.truth["valid"] & np.isfinite(h)
    r = np.full(h.shape, np.nan)
    r[v], offset = remove_offset(h[v] - case.truth["yaw"][v])
    s = stats(r)
    realised, floor = floor_removed_rms(r)
    systematic = binned_means(case.score.t_s, r, SYSTEMATIC_BIN_S)
    return {"rms": s["rms"], "p95": s["p95"], "offset": offset, "n": s["n"], "residual": r,
            "realised": realised, "floor": floor,
            "realised_1s": float(np.sqrt(np.mean(systematic ** 2))) if systematic.size else float("nan")}


def lag_cost(case, lag_s: float) -> float:
    """Heading rate times lag, RMS over the held-back part (deg): the heading error a magnetometer lag of ``lag_s``
    causes at the recording's own turn rates through the horizontal field alone (tilt rates add more through the
    vertical field; the benchmark also measures the whole cost as the difference of the two scorings)."""
    if case.kind == "scatter" or not np.isfinite(lag_s):
        return float("nan")
    rate = heading_rate_deg_s(case)[case.truth["valid"]]
    return float(np.sqrt(np.mean((rate * lag_s) ** 2))) if rate.size else float("nan")


# ------------------------------------------------------------------------------- the prediction (target (c))
def predicted_deg(cal: Calibration, level_only: bool = False, without_lag: bool = False) -> float:
    """The predicted part (deg) target (c) compares: the worse of level and 30 deg tilt, or the level figure alone
    for a car, which is scored on level driving (its tilt30 figure costs a tilt it never has). ``without_lag``: that
    figure less the prediction's own lag part, sqrt(pred^2 - from_lag^2) (the figure --max-heading-error judges,
    ``quality.figures.judged_heading_error_deg``): what the lag-removed table's realised is compared with."""
    pred = (cal.quality or {}).get("predicted_heading_error_deg") or {}
    parts = {k: pred.get(k) for k in (("level",) if level_only else ("level", "tilt30"))}
    if without_lag:
        parts["from_lag"] = pred.get("from_lag")
    value = judged_heading_error_deg(parts)
    return float("nan") if value is None else value


def lag_offsets(rows: list[dict], ratio_ok: float) -> list[str]:
    """Where the headline's (c) passes and the lag-removed one misses: the headline rests on the lag part, predicted
    sqrt(pred^2 - pred_no_lag^2) against realised sqrt(headline^2 - lag-removed^2) (the parts add in quadrature)."""
    out = []
    for r in rows:
        if not (r.get("ratio", np.nan) <= ratio_ok < r["ratio_lag"]):
            continue
        mine = auto_name(r["case"])
        head, rest = r["scores"][mine]["realised"], r["scores_lag"][mine]["realised"]
        lag_pred = float(np.sqrt(max(r["pred"] ** 2 - r["pred_no_lag"] ** 2, 0.0)))
        lag_real = float(np.sqrt(max(head ** 2 - rest ** 2, 0.0)))
        out.append(f"; {r['case'].name}'s headline {r['ratio']:.1f}x rests on its lag part, predicted "
                   f"{lag_pred:.2f} deg against {lag_real:.2f} realised (sqrt({head:.2f}^2 - {rest:.2f}^2)): "
                   f"over-predicted, it offsets the rest's {r['ratio_lag']:.1f}x")
    return out
