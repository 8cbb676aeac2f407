"""A simulated flight with its truth: ``simulate --scenario flight``.

``simulate_flight`` returns the flight as arrays (``SimulatedFlight``: one clock, the logged attitude at the
magnetometer times) and its truth; ``compasscal.flight.simulated_log`` makes the ``FlightLog`` the in-flight
calibration reads (a layer above this one), and ``write_flight_csv`` writes it as a flight CSV.

A multicopter flies for ``duration_s`` (default 10 min): hover, slow yaw turns, banked circuits and forward legs,
climbs and descents. Its compass has hard iron, symmetric soft iron, a small mounting rotation and an interference
field proportional to the battery current (5-60 A, following the throttle); its readings lag the attitude by
``lag_s``. The logged attitude is the truth plus white roll/pitch noise and a slowly wandering yaw error, as an EKF's
would be. Truth convention: raw = D b + o + c s with W = D^-1, so the calibration is W (raw - o - c s).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from ..core.atomic import write_text_atomic
from ..geomag import decimal_year
from ..geomag import field as geomag_field
from ..io import write_table

SITE = (-35.36, 149.17, 0.6)      # lat_deg, lon_deg, alt_km (a field of 57 uT, dip -66 deg)
DATE = np.datetime64("2026-06-01T10:00:00", "ms")
RATE_HZ = 50.0


@dataclass(frozen=True)
class SimulatedFlight:
    """The flight as a log would hold it: magnetometer (uT, raw, body FRD), logged attitude, current and throttle
    on one clock ``t_s``, at the fixed ``SITE`` and ``DATE``."""

    t_s: np.ndarray
    mag_ut: np.ndarray
    #: the logged (EKF-like) attitude, R_body_to_ned at t_s
    attitude: Rotation
    current_a: np.ndarray
    throttle: np.ndarray
    site: tuple[float, float, float] = SITE
    date: np.datetime64 = DATE


@dataclass(frozen=True)
class FlightTruth:
    W: np.ndarray
    offset_ut: np.ndarray
    coefficients_ut_per_a: np.ndarray
    lag_s: float
    mount_rotation_deg: float
    field_ned_ut: np.ndarray
    declination_deg: float
    true_attitude: Rotation
    true_field_body_ut: np.ndarray      # noise-free, undistorted body field at the magnetometer times
    current_a: np.ndarray

    def readings(self, b_body: np.ndarray, current_a: np.ndarray) -> np.ndarray:
        """The noise-free raw readings of the body fields ``b_body`` at the currents ``current_a``: D b + o + c s."""
        return b_body @ np.linalg.inv(self.W).T + self.offset_ut + current_a[:, None] * self.coefficients_ut_per_a

    def to_dict(self) -> dict[str, Any]:
        return {"W": self.W.tolist(), "offset_uT": self.offset_ut.tolist(),
                "interference": {"signal": "current", "coefficients": self.coefficients_ut_per_a.tolist(),
                                 "units": "uT per A"},
                "lag_s": self.lag_s, "mount_rotation_deg": self.mount_rotation_deg,
                "field_ned_uT": self.field_ned_ut.tolist(), "declination_deg": self.declination_deg,
                "site": {"lat_deg": SITE[0], "lon_deg": SITE[1], "alt_km": SITE[2]}, "date": str(DATE)}


def _smooth_noise(rng: np.random.Generator, n: int, sigma_samples: float, rms: float) -> np.ndarray:
    x = gaussian_filter1d(rng.standard_normal(n), sigma_samples, mode="wrap")
    return x * (rms / np.std(x))


def simulate_flight(*, seed: int = 0, duration_s: float = 600.0, rate_hz: float = RATE_HZ, hard_iron_ut: float = 40.0,
                    soft_iron: float = 0.06, mount_deg: float | None = None, interference_ut_at_40a: float = 10.0,
                    lag_s: float | None = None, attitude_noise_deg: float = 0.3, yaw_wander_deg: float = 1.0,
                    mag_noise_ut: float = 0.1, hover_only: bool = False, hover_yaw_turns: bool = True,
                    agility: float = 1.0, wobble_deg: float | None = None) -> tuple[SimulatedFlight, FlightTruth]:
    """The flight (CSV-like: one clock, attitude at the magnetometer times) and its truth.

    ``hover_only``: a level hover at constant throttle (with slow yaw turns unless ``hover_yaw_turns`` is False),
    the case that cannot separate the offsets from the current term. ``agility``: rotation-rate multiplier.
    ``wobble_deg``: instead of the flight, a hover heading 40 deg whose yaw, pitch and roll wobble by this much
    (sinusoids of 3, 5 and 7 cycles per ``duration_s``) at the flight's varying throttle: a flight that barely turns
    (the still-flight fit's case, ``benchmarks/bench_flight.py --still-sweep``)."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    phase = 2 * np.pi * t / duration_s
    throttle = np.clip(0.55 + 0.25 * np.sin(3 * phase) + 0.12 * np.sin(13 * phase), 0.3, 0.92)
    if wobble_deg is not None:
        a = np.radians(wobble_deg)
        yaw, pitch, roll = np.radians(40.0) + a * np.sin(3 * phase), a * np.sin(5 * phase + 1), a * np.sin(7 * phase)
    elif hover_only:
        # a level hover at constant throttle, with (or without) a few slow yaw turns
        yaw = (3 * phase if hover_yaw_turns else np.radians(20.0)) + np.radians(2.0) * np.sin(3 * phase)
        roll = np.radians(1.0 * np.sin(37 * phase))
        pitch = np.radians(1.0 * np.sin(29 * phase))
        throttle = 0.5 + 0.002 * np.sin(11 * phase)
    else:
        # yaw: several full turns plus wandering; banked circuits; forward legs with pitch. ``agility`` speeds
        # every rotation up (a lag shows only against fast rotation)
        k = agility
        yaw = 6 * k * phase + 0.8 * np.sin(5 * k * phase) + 0.3 * np.sin(17 * k * phase)
        roll = np.radians(25.0 * np.sin(9 * k * phase) * np.abs(np.sin(2 * phase)) + 4.0 * np.sin(41 * k * phase))
        pitch = np.radians(-15.0 * np.sin(7 * k * phase) ** 2 + 6.0 * np.sin(23 * k * phase))
    current = 5.0 + 55.0 * (throttle - 0.3) / 0.62                   # 5-60 A
    true_att = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]))

    res = geomag_field(SITE[0], SITE[1], SITE[2], decimal_year(DATE))
    f_ned = np.array([float(res.north_nT), float(res.east_nT), float(res.down_nT)]) * 1e-3
    lag = float(rng.uniform(0.0, 0.05)) if lag_s is None else float(lag_s)
    mount = float(rng.uniform(2.0, 4.0)) if mount_deg is None else float(mount_deg)
    axis = rng.standard_normal(3)
    R_mount = Rotation.from_rotvec(np.radians(mount) * axis / np.linalg.norm(axis)).as_matrix()
    S = rng.uniform(-soft_iron, soft_iron, (3, 3))
    S = 0.5 * (S + S.T)
    D = (np.eye(3) + S) @ R_mount
    o = rng.standard_normal(3)
    o *= hard_iron_ut * rng.uniform(0.6, 1.0) / np.linalg.norm(o)
    c = rng.standard_normal(3)
    c *= interference_ut_at_40a / 40.0 / np.linalg.norm(c)

    # the magnetometer sample stamped t measured the field at t - lag
    att_lagged = Rotation.from_euler("ZYX", np.column_stack([np.interp(t - lag, t, np.unwrap(yaw)),
                                                             np.interp(t - lag, t, pitch),
                                                             np.interp(t - lag, t, roll)]))
    b_true = att_lagged.inv().apply(np.tile(f_ned, (n, 1)))
    raw = b_true @ D.T + o + current[:, None] * c + rng.normal(0, mag_noise_ut, (n, 3))

    yaw_err = _smooth_noise(rng, n, 20 * rate_hz, np.radians(yaw_wander_deg))
    logged = Rotation.from_euler("ZYX", np.column_stack([
        yaw + yaw_err, pitch + rng.normal(0, np.radians(attitude_noise_deg), n),
        roll + rng.normal(0, np.radians(attitude_noise_deg), n)]))
    flight = SimulatedFlight(t_s=t, mag_ut=raw, attitude=logged, current_a=current, throttle=throttle)
    truth = FlightTruth(np.linalg.inv(D), o, c, lag, mount, f_ned, float(res.declination_deg), true_att, b_true,
                        current)
    return flight, truth


def write_flight_csv(path: str | os.PathLike, *, seed: int = 0, duration_s: float = 600.0,
                     noise_ut: float | None = None, rate_hz: float = RATE_HZ) -> tuple[Path, Path]:
    """Write the simulated flight as a flight CSV (t, mx_uT.., qw.., lat, lon, alt_m, current_a, throttle) and its
    truth as <name>.truth.json beside it."""
    noise: dict[str, Any] = {} if noise_ut is None else {"mag_noise_ut": noise_ut}
    flight, truth = simulate_flight(seed=seed, duration_s=duration_s, rate_hz=rate_hz, **noise)
    q = flight.attitude.as_quat(scalar_first=True)
    n = flight.t_s.size
    cols = {"t": flight.t_s, "mx_uT": flight.mag_ut[:, 0], "my_uT": flight.mag_ut[:, 1], "mz_uT": flight.mag_ut[:, 2],
            "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3], "lat": np.full(n, SITE[0]),
            "lon": np.full(n, SITE[1]), "alt_m": np.full(n, SITE[2] * 1e3), "current_a": flight.current_a,
            "throttle": flight.throttle}
    out = Path(path)
    write_table(out, cols, precision=10)
    tpath = out.with_name(out.stem + ".truth.json")
    # "recording": whose truth it is (compasscal simulate refuses to replace another output's)
    write_text_atomic(tpath, json.dumps({**truth.to_dict(), "recording": out.name}, indent=2) + "\n")
    return out, tpath
