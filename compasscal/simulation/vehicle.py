"""A simulated vehicle with known truth: the paper's compass (raw counts, Table 1 scales and offsets, dip 59 deg 31')
on a vehicle that adds hard iron (and optionally soft iron), recorded the four ways of the paper's procedure plus a
full-sphere rotation of the mounted compass as the reference.

Model: body field ``b = R^T b_ned`` (unit field; ``D`` maps it to counts), bench ``m = D b + o_s``, mounted
``m = D S_v b + o_total`` with ``o_total = o_s + o_vehicle`` (additive offsets) and ``S_v`` the vehicle's soft iron
(identity by default). The site is near Shenyang (the paper's institute), at the latitude where WMM2025 gives the
paper's dip, so the methods that use the field model see the simulated field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import geomag
from ..core.atomic import write_text_atomic
from ..core.errors import InputError
from ..geometry.attitude import wrap180, wrap360
from ..geometry.rotations import R_body_to_ned_from_euler
from ..geometry.heading import tilt_compensated_heading
from ..io import write_table
from ..data.recording import Recording
from ..core.units import STANDARD_GRAVITY_MPS2
from .sensor import PAPER_OFFSET_COUNTS, PAPER_SCALE_COUNTS, attitude_trajectory, body_rate, field_ned

#: the sensor's own bias (counts); with the vehicle's hard iron it adds up to Table 1's total (18.5, 18, -43.5),
#: so the vehicle's Z hard iron is -41 (the paper's printed value; see the sign erratum for its Hz2 - Hz1 = +41)
SIM_SENSOR_OFFSET = (6.0, -4.0, -2.5)
#: a site near Shenyang where WMM2025 (2026-06-01) gives an inclination of 59.517 deg, the paper's 59 deg 31'
SIM_SITE = {"lat": 41.168, "lon": 123.43, "alt_km": 0.05, "date": "2026-06-01"}
#: true heading of the vehicle in its level pose (deg), as a surveyed line would give it
SIM_HEADING_DEG = 63.0
SIM_NOISE_COUNTS = 1.5
ACCEL_NOISE_MPS2 = 0.02
GYRO_NOISE_RAD_S = 0.002

COLUMNS = ("t", "mx", "my", "mz", "ax", "ay", "az", "gx", "gy", "gz")
PARTS = ("bench", "bench_level", "turn", "vehicle_level", "reference")


@dataclass
class VehicleSimulation:
    recordings: dict[str, Recording]
    truth: dict[str, Any]
    plan: dict[str, Any] = field(default_factory=dict)

    @property
    def total_offset(self) -> np.ndarray:
        return np.asarray(self.truth["total_offset"])


def vehicle_soft_iron_matrix(amount: float) -> np.ndarray:
    """A horizontal, symmetric soft-iron term of the kind a vehicle body causes (+-amount on x/y, amount/2 xy)."""
    return np.eye(3) + amount * np.array([[1.0, 0.5, 0.0], [0.5, -1.0, 0.0], [0.0, 0.0, 0.0]])


def site_field(site: dict | None = None) -> tuple[float, float]:
    """(inclination, declination) in degrees from WMM2025 at the site."""
    s = site or SIM_SITE
    r = geomag.field(s["lat"], s["lon"], s["alt_km"], s["date"])
    return float(r.inclination_deg), float(r.declination_deg)


def _record(euler: np.ndarray, D: np.ndarray, offset: np.ndarray, b_ned: np.ndarray, noise: float,
            rng: np.random.Generator, duration_s: float, source: str,
            extra_accel: np.ndarray | None = None) -> Recording:
    n = euler.shape[0]
    R = R_body_to_ned_from_euler(euler[:, 0], euler[:, 1], euler[:, 2])
    b_body = np.einsum("nji,j->ni", R, b_ned)
    mag = b_body @ D.T + offset + rng.normal(scale=noise, size=(n, 3))
    accel = np.einsum("nji,j->ni", R, np.array([0.0, 0.0, -STANDARD_GRAVITY_MPS2]))
    if extra_accel is not None:  # the vehicle's own acceleration (body axes), e.g. centripetal in a circle
        accel = accel + extra_accel
    accel = accel + rng.normal(scale=ACCEL_NOISE_MPS2, size=(n, 3))
    dt = duration_s / n
    gyro = body_rate(R, dt) + rng.normal(scale=GYRO_NOISE_RAD_S, size=(n, 3))
    return Recording(mag=mag, units="counts", t_s=np.arange(n) * dt, accel_mps2=accel, gyro_rad_s=gyro,
                     reference_heading_deg=wrap360(np.degrees(euler[:, 0])), source=source)


def _static(n: int, yaw_deg: float, tilt: float, direction_rad: float) -> np.ndarray:
    e = np.zeros((n, 3))
    e[:, 0] = math.radians(yaw_deg)
    e[:, 1] = math.radians(tilt) * math.cos(direction_rad)
    e[:, 2] = math.radians(tilt) * math.sin(direction_rad)
    return e


def simulate_vehicle(*, seed: int = 0, noise_std: float | None = None, tilt_deg: float = 3.0,
                     vehicle_soft_iron: float = 0.0, n_bench: int = 2000, n_level: int = 200, n_turn: int = 2000,
                     turn_deg: float = 720.0, distortion=None, sensor_offset=SIM_SENSOR_OFFSET,
                     total_offset=PAPER_OFFSET_COUNTS, heading_deg: float = SIM_HEADING_DEG,
                     bench_level_tilt_deg: float | None = None, vehicle_level_tilt_deg: float | None = None,
                     bench_motion: str = "sphere", centripetal_mps2: float = 0.0) -> VehicleSimulation:
    """The five recordings of a vehicle calibration, in memory. ``tilt_deg``: tilt of each "level" pose (in a
    random direction) and the largest tilt during the turn (half a ground slope, half bumps). The slope is a plane
    rising toward a random azimuth (``truth["turn_uphill_deg"]``): pitch ``+slope cos(yaw - uphill)`` (nose up
    heading uphill, FRD), roll ``slope sin(yaw - uphill)`` (right side down with the uphill side on the left).
    There is no body roll in the turn (``simulation.driving`` has it: outward, against the lateral acceleration).

    ``centripetal_mps2`` > 0 makes the turn car-like: the vehicle stands still for the first and last 30 % of the
    turn recording and drives a circle in between, where the accelerometer also feels the centripetal acceleration
    a = v^2 / r toward the circle's centre (body +y for a clockwise turn, FRD), which per-sample tilt mistakes for
    roll."""
    rng = np.random.default_rng(seed)
    noise = SIM_NOISE_COUNTS if noise_std is None else float(noise_std)
    D = np.diag(PAPER_SCALE_COUNTS) if distortion is None else np.asarray(distortion, dtype=float).reshape(3, 3)
    o_s = np.asarray(sensor_offset, dtype=float)
    o_t = np.asarray(total_offset, dtype=float)
    S_v = vehicle_soft_iron_matrix(vehicle_soft_iron)
    D_mounted = D @ S_v
    dip, dec = site_field()
    b_ned = field_ned(1.0, dip, dec)
    recs: dict[str, Recording] = {}
    if bench_motion == "sphere":
        e_bench = attitude_trajectory("sphere", n_bench, rng)
    elif bench_motion == "turn":  # poor coverage: a bench "rotation" that only turns the module about z
        e_bench = attitude_trajectory("turn", n_bench, rng, turn_deg=720.0, wobble_deg=3.0)
    else:
        raise InputError(f"unknown bench motion {bench_motion!r}")
    recs["bench"] = _record(e_bench, D, o_s, b_ned, noise, rng, 200.0, f"vehicle bench (seed {seed})")
    t1 = tilt_deg if bench_level_tilt_deg is None else bench_level_tilt_deg
    recs["bench_level"] = _record(_static(n_level, rng.uniform(0, 360), t1, rng.uniform(0, 2 * np.pi)), D, o_s,
                                  b_ned, noise, rng, 20.0, "vehicle bench level")
    u = np.linspace(0.0, 1.0, n_turn, endpoint=False)
    if centripetal_mps2 > 0:
        prog = np.clip((u - 0.3) / 0.4, 0.0, 1.0)       # standing, circling at a constant rate, standing
        moving = (u >= 0.3) & (u < 0.7)
    else:
        prog = u
        moving = np.zeros(n_turn, dtype=bool)
    yaw = math.radians(rng.uniform(0, 360)) + math.radians(turn_deg) * prog
    slope, bumps, a_s = tilt_deg / 2, tilt_deg / 2, rng.uniform(0, 2 * np.pi)
    ph = rng.uniform(0, 2 * np.pi, 2)
    # a plane rising toward azimuth a_s: heading uphill pitches the nose up, heading a_s + 90 deg (uphill on the
    # left) rolls the right side down, so the body's down axis stays the plane's normal in NED (it was nose-down
    # uphill: a tilt turning at twice the heading, no plane)
    pitch = np.radians(slope * np.cos(yaw - a_s) + bumps * np.sin(2 * np.pi * 9.1 * u + ph[0]))
    roll = np.radians(slope * np.sin(yaw - a_s) + bumps * np.sin(2 * np.pi * 13.7 * u + ph[1]))
    turn_s = max(240.0 * turn_deg / 720.0, 20.0)
    lateral = None
    if centripetal_mps2 > 0:
        lateral = np.zeros((n_turn, 3))
        lateral[moving, 1] = math.copysign(centripetal_mps2, turn_deg)
    recs["turn"] = _record(np.stack([yaw, pitch, roll], 1), D_mounted, o_t, b_ned, noise, rng, turn_s,
                           "vehicle turn" + (f" (car-like, {centripetal_mps2:g} m/s^2 centripetal)"
                                             if centripetal_mps2 > 0 else ""), extra_accel=lateral)
    t2 = tilt_deg if vehicle_level_tilt_deg is None else vehicle_level_tilt_deg
    recs["vehicle_level"] = _record(_static(n_level, heading_deg, t2, rng.uniform(0, 2 * np.pi)), D_mounted, o_t,
                                    b_ned, noise, rng, 20.0, "vehicle level")
    recs["reference"] = _record(attitude_trajectory("sphere", n_bench, rng), D_mounted, o_t, b_ned, noise, rng,
                                200.0, "vehicle reference (full rotation, mounted)")
    truth = {"format": "compasscal-vehicle-truth/1", "sensor_offset": o_s.tolist(),
             "vehicle_hard_iron": (o_t - o_s).tolist(), "total_offset": o_t.tolist(), "distortion": D.tolist(),
             "vehicle_soft_iron": S_v.tolist(), "matrix_bench": np.linalg.inv(D).tolist(),
             "matrix_mounted": np.linalg.inv(D_mounted).tolist(), "field_strength": 1.0, "dip_deg": dip,
             "declination_deg": dec, "noise_std": noise, "tilt_deg": tilt_deg, "heading_deg": heading_deg,
             "units": "counts", "seed": seed, "site": dict(SIM_SITE), "centripetal_mps2": centripetal_mps2,
             "turn_slope_deg": slope, "turn_uphill_deg": float(np.degrees(a_s) % 360.0)}
    plan = {"bench": "bench", "bench_level": "bench_level", "turn": "turn", "vehicle_level": "vehicle_level",
            "reference": "reference", "lat": SIM_SITE["lat"], "lon": SIM_SITE["lon"], "alt_km": SIM_SITE["alt_km"],
            "date": SIM_SITE["date"], "heading_deg": heading_deg, "units": "counts"}
    return VehicleSimulation(recordings=recs, truth=truth, plan=plan)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    return json.dumps(str(v))


#: default sample counts of simulate_vehicle: the rotations and the turn, and each level pose
DEFAULT_N_MOTION = 2000
DEFAULT_N_LEVEL = 200


def sample_counts(samples: int | None = None, *, n_bench: int | None = None, n_turn: int | None = None,
                  n_level: int | None = None) -> dict[str, int]:
    """The per-recording sample counts: ``samples`` (``compasscal simulate -n``) sets the bench rotation, the turn
    and the reference rotation to that many samples and each level pose to a tenth of it (at least 2); ``n_bench``
    (bench and reference), ``n_turn`` and ``n_level`` override it one by one."""
    def count(name: str, value: Any, default: int) -> int:
        if value is None:
            return default
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 2:
            raise InputError(f"{name} must be a whole number of samples >= 2, got {value!r}")
        return int(value)

    base = count("samples (-n)", samples, DEFAULT_N_MOTION)
    level_default = DEFAULT_N_LEVEL if samples is None else max(2, base // 10)
    return {"n_bench": count("n_bench", n_bench, base), "n_turn": count("n_turn", n_turn, base),
            "n_level": count("n_level", n_level, level_default)}


def vehicle_simulation_paths(output) -> tuple[dict[str, Path], Path, Path]:
    """The files ``write_vehicle_simulation(output)`` writes: {part: <stem>_<part>.csv}, the truth and the plan
    (so that a caller can check every one of them before the first is written)."""
    out = Path(output)
    stem = out.stem if out.suffix else out.name
    return ({part: out.parent / f"{stem}_{part}.csv" for part in PARTS}, out.parent / f"{stem}.truth.json",
            out.parent / f"{stem}.plan.toml")


def write_vehicle_simulation(output, *, seed: int = 0, noise_std: float | None = None, tilt_deg: float = 3.0,
                             vehicle_soft_iron: float = 0.0, samples: int | None = None, n_bench: int | None = None,
                             n_turn: int | None = None, n_level: int | None = None) -> list[Path]:
    """Write <stem>_bench.csv, <stem>_bench_level.csv, <stem>_turn.csv, <stem>_vehicle_level.csv,
    <stem>_reference.csv (full rotation, mounted), <stem>.truth.json and <stem>.plan.toml beside ``output``.

    ``samples`` (``compasscal simulate --scenario vehicle -n N``): N samples in the bench rotation, the turn and the
    reference rotation, N/10 (at least 2) in each level pose; default 2000 and 200. ``n_bench`` (bench and
    reference), ``n_turn`` and ``n_level`` set one count each (see ``sample_counts``).
    ``compasscal vehicle <stem>.plan.toml`` then runs the procedure on them."""
    counts: dict[str, Any] = sample_counts(samples, n_bench=n_bench, n_turn=n_turn, n_level=n_level)
    csv_paths, truth_path, plan_path = vehicle_simulation_paths(output)
    folder, stem = truth_path.parent, truth_path.name[:-len(".truth.json")]
    folder.mkdir(parents=True, exist_ok=True)
    sim = simulate_vehicle(seed=seed, noise_std=noise_std, tilt_deg=tilt_deg, vehicle_soft_iron=vehicle_soft_iron,
                           **counts)
    paths: list[Path] = []
    names: dict[str, str] = {}
    for part in PARTS:
        rec = sim.recordings[part]
        path = csv_paths[part]
        assert rec.t_s is not None and rec.accel_mps2 is not None and rec.gyro_rad_s is not None  # all simulated
        cols = {"t": rec.t_s, "mx": rec.mag[:, 0], "my": rec.mag[:, 1], "mz": rec.mag[:, 2],
                "ax": rec.accel_mps2[:, 0], "ay": rec.accel_mps2[:, 1], "az": rec.accel_mps2[:, 2],
                "gx": rec.gyro_rad_s[:, 0], "gy": rec.gyro_rad_s[:, 1], "gz": rec.gyro_rad_s[:, 2]}
        write_table(path, cols, precision=12)
        paths.append(path)
        names[part] = path.name
    truth = dict(sim.truth)
    truth["files"] = names
    truth["samples"] = {part: len(sim.recordings[part]) for part in PARTS}
    write_text_atomic(truth_path, json.dumps(truth, indent=2) + "\n")
    paths.append(truth_path)
    plan = dict(sim.plan)
    plan.update(names)
    lines = [f"# compasscal vehicle plan: the simulated vehicle (seed {seed}, tilt {tilt_deg:g} deg, noise "
             f"{sim.truth['noise_std']:g} counts, vehicle soft iron {vehicle_soft_iron:g}; {counts['n_bench']} bench / "
             f"{counts['n_turn']} turn / {counts['n_level']} level samples)",
             "# run with: compasscal vehicle " + f"{stem}.plan.toml -o {stem}.cal.json", ""]
    lines += [f"{k} = {_toml_value(v)}" for k, v in plan.items()]
    write_text_atomic(plan_path, "\n".join(lines) + "\n")
    paths.append(plan_path)
    return paths


# ---------------------------------------------------------------------------------------------------- evaluation
def heading_errors_deg(offset: np.ndarray, matrix: np.ndarray, truth: dict, *, tilt_deg: float = 0.0,
                       n_yaw: int = 360, n_dir: int = 8) -> np.ndarray:
    """Heading error (deg) of a calibration of the mounted compass over 360 deg of yaw (and, when tilted, ``n_dir``
    tilt directions), noise-free, tilt-compensated with the true pitch and roll."""
    D = np.asarray(truth["distortion"]) @ np.asarray(truth["vehicle_soft_iron"])
    o_t = np.asarray(truth["total_offset"])
    b_ned = field_ned(1.0, truth["dip_deg"], truth["declination_deg"])
    yaw = np.radians(np.arange(n_yaw) * 360.0 / n_yaw)
    if tilt_deg:
        a = np.arange(n_dir) * 2 * np.pi / n_dir
        Y, A = np.meshgrid(yaw, a, indexing="ij")
        pitch, roll = np.radians(tilt_deg) * np.cos(A.ravel()), np.radians(tilt_deg) * np.sin(A.ravel())
        yaw = Y.ravel()
    else:
        pitch = roll = np.zeros_like(yaw)
    R = R_body_to_ned_from_euler(yaw, pitch, roll)
    b = np.einsum("nji,j->ni", R, b_ned)
    m = b @ D.T + o_t
    c = (m - np.asarray(offset)) @ np.asarray(matrix).T
    psi_cal = tilt_compensated_heading(c, np.degrees(pitch), np.degrees(roll)).heading_deg
    psi_true = tilt_compensated_heading(b, np.degrees(pitch), np.degrees(roll)).heading_deg
    return wrap180(psi_cal - psi_true)


def worst_heading_error_deg(offset, matrix, truth: dict, tilt_deg: float = 0.0) -> float:
    return float(np.max(np.abs(heading_errors_deg(offset, matrix, truth, tilt_deg=tilt_deg))))
