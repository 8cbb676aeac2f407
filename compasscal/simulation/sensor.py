"""Synthetic recordings with known truth: attitude trajectories, a distorted magnetometer, accelerometer and gyro.

Frames: body axes FRD (x forward, y right, z down), navigation NED, attitude ``R_body_to_ned = Rz(yaw) Ry(pitch)
Rx(roll)``. The true field in the body frame is ``b = R_body_to_ned^T b_ned``; the magnetometer reads
``m = D b + o + noise`` (``D`` = soft iron x scale x non-orthogonality x mounting rotation, ``o`` = hard iron);
the accelerometer reads specific force ``f = R_body_to_ned^T (0, 0, -g)`` and the gyro the body rate.
The true calibration is ``W = D^-1`` with ``|W (m - o)| = F``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..data.calibration import Calibration, Frame
from ..core.errors import InputError
from ..geometry.attitude import wrap360
from ..geometry.rotations import R_body_to_ned_from_euler, euler_from_R, random_rotation, small_rotation
from ..data.recording import Recording
from ..core.units import STANDARD_GRAVITY_MPS2

MOTIONS = ("sphere", "tilt", "turn", "random")


def field_ned(field_strength: float, dip_deg: float, declination_deg: float = 0.0) -> np.ndarray:
    """Earth field vector in NED from strength, dip (positive down) and declination (positive east)."""
    dip, dec = np.radians(dip_deg), np.radians(declination_deg)
    return field_strength * np.array([np.cos(dip) * np.cos(dec), np.cos(dip) * np.sin(dec), np.sin(dip)])


def random_distortion(rng: np.random.Generator, soft_iron: float = 0.05, nonorthogonality_deg: float = 2.0,
                      misalignment_deg: float = 0.0) -> np.ndarray:
    """A distortion D = S (symmetric soft iron/scale, +-soft_iron) x N (non-orthogonality) x R (mounting)."""
    a = rng.uniform(-soft_iron, soft_iron, size=(3, 3))
    S = np.eye(3) + (a + a.T) / 2
    e = np.radians(nonorthogonality_deg) * rng.uniform(-1, 1, size=3)
    # lower-triangular non-orthogonality: each axis tilted towards the previous ones
    N = np.array([[1.0, 0.0, 0.0], [np.sin(e[0]), np.cos(e[0]), 0.0], [np.sin(e[1]), np.sin(e[2]), 1.0]])
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    R = small_rotation(rng, misalignment_deg) if misalignment_deg else np.eye(3)
    return S @ N @ R


def tilt_per_axis_deg(tilt_from_level_deg: float) -> float:
    """The per-axis limit of motion ``tilt`` (pitch and roll each within it) whose tilt from level peaks at
    ``tilt_from_level_deg`` (0-90): cos(tilt) = cos(pitch) cos(roll), largest where both peak (14.2 deg for 20)."""
    return float(np.degrees(np.arccos(np.sqrt(np.cos(np.radians(tilt_from_level_deg))))))


def attitude_trajectory(motion: str, n: int, rng: np.random.Generator, *, max_tilt_deg: float = 20.0, turn_deg: float = 720.0, wobble_deg: float = 3.0) -> np.ndarray:
    """Euler angles (n, 3) = (yaw, pitch, roll) in rad along a smooth trajectory.

    ``sphere``: three incommensurate rotations that visit every orientation; ``tilt``: yaw sweeps while pitch and
    roll each stay within +-max_tilt_deg (a vehicle that is not tipped over): a per-axis limit, the tilt from level
    reaching arccos(cos^2 max_tilt_deg) where both peak (28 deg for 20; ``tilt_per_axis_deg`` gives the per-axis limit
    of a tilt from level); ``turn``: a constant-rate turn of
    ``turn_deg`` with +-wobble_deg of pitch and roll; ``random``: independent uniform orientations (not smooth).
    """
    if motion not in MOTIONS:
        raise InputError(f"unknown motion {motion!r}; use one of {', '.join(MOTIONS)}")
    u = np.linspace(0.0, 1.0, n, endpoint=False)
    phase = rng.uniform(0, 2 * np.pi, size=4)
    if motion == "sphere":
        yaw = 2 * np.pi * 9.0 * u + phase[0]
        roll = 2 * np.pi * 14.3 * u + phase[2]
        # sin(pitch) follows a triangle wave, i.e. is uniform in [-1, 1], and roll is uniform: gravity directions
        # cover the sphere evenly (a dense Lissajous path)
        frac = (23.7 * u + phase[1] / (2 * np.pi)) % 1.0
        pitch = np.arcsin(0.999 * (2 * np.abs(2 * frac - 1) - 1))
        return np.stack([yaw, pitch, roll], 1)
    if motion == "tilt":
        tilt = np.radians(max_tilt_deg)
        yaw = 2 * np.pi * 3.0 * u + phase[0]
        pitch = tilt * np.sin(2 * np.pi * 11.7 * u + phase[1])
        roll = tilt * np.sin(2 * np.pi * 17.3 * u + phase[2])
        return np.stack([yaw, pitch, roll], 1)
    if motion == "turn":
        w = np.radians(wobble_deg)
        yaw = np.radians(turn_deg) * u + phase[0]
        pitch = w * np.sin(2 * np.pi * 9.1 * u + phase[1])
        roll = w * np.sin(2 * np.pi * 13.7 * u + phase[2])
        return np.stack([yaw, pitch, roll], 1)
    R = random_rotation(rng, n)
    return euler_from_R(R)


def body_rate(R: np.ndarray, dt_s: float) -> np.ndarray:
    """Body angular rate (n, 3) rad/s from a sampled attitude, by central differences of R^T dR/dt."""
    dR = np.gradient(R, dt_s, axis=0)
    omega = np.einsum("nji,njk->nik", R, dR)  # R^T dR, skew-symmetric
    return np.stack([omega[:, 2, 1] - omega[:, 1, 2], omega[:, 0, 2] - omega[:, 2, 0],
                     omega[:, 1, 0] - omega[:, 0, 1]], 1) / 2


@dataclass(frozen=True)
class SimulationTruth:
    """What the simulated magnetometer really was (written beside the data as JSON)."""

    offset: np.ndarray
    distortion: np.ndarray
    field_strength: float
    dip_deg: float
    declination_deg: float
    noise_std: float
    units: str
    motion: str
    seed: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def matrix(self) -> np.ndarray:
        """The ideal correction W = D^-1 (maps raw-minus-offset into the body frame)."""
        return np.linalg.inv(self.distortion)

    def calibration(self) -> Calibration:
        return Calibration(offset=self.offset, matrix=self.matrix, field_strength=self.field_strength,
                           units=self.units, model="truth", frame=Frame.ACCELEROMETER)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["offset"] = np.asarray(self.offset).tolist()
        d["distortion"] = np.asarray(self.distortion).tolist()
        d["matrix"] = self.matrix.tolist()
        d["format"] = "compasscal-truth/1"
        return d


@dataclass(frozen=True)
class Simulation:
    recording: Recording
    truth: SimulationTruth
    #: attitude per sample, (n, 3, 3)
    R_body_to_ned: np.ndarray
    #: true body-frame field per sample, (n, 3)
    field_body: np.ndarray


def simulate(n: int = 1000, *, motion: str = "sphere", field_strength: float = 50.0, dip_deg: float = 60.0,
             declination_deg: float = 0.0, offset=None, distortion=None, noise_std: float = 0.3,
             accel_noise_mps2: float = 0.02, gyro_noise_rad_s: float = 0.002, duration_s: float = 120.0,
             max_tilt_deg: float = 20.0, turn_deg: float = 720.0, wobble_deg: float = 3.0,
             soft_iron: float = 0.05, nonorthogonality_deg: float = 2.0, misalignment_deg: float = 0.0,
             hard_iron: float = 50.0, units: str = "uT", seed: int = 0, with_accel: bool = True,
             with_gyro: bool = True) -> Simulation:
    """Simulate a recording. ``offset``/``distortion`` default to random ones drawn from ``seed``.

    ``hard_iron`` is the magnitude of the random offset, ``soft_iron`` the +- range of the symmetric distortion,
    all in ``units``/relative. Noise is white Gaussian with ``noise_std`` per axis, in ``units``. The motion takes
    ``duration_s`` whatever ``n`` (the sample rate is n / duration), so body rates stay those of a hand or vehicle.
    """
    if n < 1:
        raise InputError("simulate: the number of samples must be >= 1")
    if not (np.isfinite(noise_std) and noise_std >= 0):
        raise InputError(f"simulate: noise must be a non-negative number, not {noise_std}")
    if not (np.isfinite(field_strength) and field_strength > 0):
        raise InputError(f"simulate: field strength must be positive, not {field_strength}")
    for name, value, low, high in (("dip", dip_deg, -90.0, 90.0), ("declination", declination_deg, -180.0, 180.0),
                                   ("maximum tilt", max_tilt_deg, 0.0, 90.0), ("misalignment", misalignment_deg,
                                                                               0.0, 180.0),
                                   ("wobble", wobble_deg, 0.0, 90.0)):
        if not (np.isfinite(value) and low <= value <= high):
            raise InputError(f"simulate: {name} must be between {low:g} and {high:g} deg, not {value}")
    rng = np.random.default_rng(seed)
    if distortion is None:
        distortion = random_distortion(rng, soft_iron, nonorthogonality_deg, misalignment_deg)
    if offset is None:
        direction = rng.normal(size=3)
        offset = hard_iron * direction / np.linalg.norm(direction)
    distortion = np.asarray(distortion, dtype=np.float64).reshape(3, 3)
    offset = np.asarray(offset, dtype=np.float64).reshape(3)
    rate_hz = n / duration_s
    euler = attitude_trajectory(motion, n, rng, max_tilt_deg=max_tilt_deg, turn_deg=turn_deg,
                                wobble_deg=wobble_deg)
    R = R_body_to_ned_from_euler(euler[:, 0], euler[:, 1], euler[:, 2])
    b_ned = field_ned(field_strength, dip_deg, declination_deg)
    b_body = np.einsum("nji,j->ni", R, b_ned)
    mag = b_body @ distortion.T + offset + rng.normal(scale=noise_std, size=(n, 3))
    t_s = np.arange(n) / rate_hz
    accel = gyro = None
    if with_accel:
        accel = np.einsum("nji,j->ni", R, np.array([0.0, 0.0, -STANDARD_GRAVITY_MPS2]))
        accel = accel + rng.normal(scale=accel_noise_mps2, size=(n, 3))
    if with_gyro and motion != "random":
        gyro = body_rate(R, 1.0 / rate_hz) + rng.normal(scale=gyro_noise_rad_s, size=(n, 3))
    truth = SimulationTruth(offset=offset, distortion=distortion, field_strength=float(field_strength),
                            dip_deg=float(dip_deg), declination_deg=float(declination_deg),
                            noise_std=float(noise_std), units=units, motion=motion, seed=int(seed))
    heading = wrap360(np.degrees(euler[:, 0]))
    rec = Recording(mag=mag, units=units, t_s=t_s, accel_mps2=accel, gyro_rad_s=gyro,
                    reference_heading_deg=heading, source=f"simulate(motion={motion}, seed={seed})")
    return Simulation(recording=rec, truth=truth, R_body_to_ned=R, field_body=b_body)


#: The paper's compass (Table 1): raw counts, offsets (18.5, 18, -43.5), scales (471.5, 504, 504.5),
#: dip 59 deg 31', declination -8 deg 39' (WMM2010, May 2011).
PAPER_OFFSET_COUNTS = (18.5, 18.0, -43.5)
PAPER_SCALE_COUNTS = (471.5, 504.0, 504.5)
PAPER_DIP_DEG = 59.0 + 31.0 / 60.0
PAPER_DECLINATION_DEG = -(8.0 + 39.0 / 60.0)

SCENARIOS = ("paper", "sphere", "tilt", "turn")


def scenario(name: str, *, n: int | None = None, seed: int = 0, noise_std: float | None = None) -> Simulation:
    """Named simulations: ``paper`` (the paper's compass in raw counts, full rotation), ``sphere``, ``tilt``
    (pitch and roll each within +-20 deg: up to 28 deg from level), ``turn`` (constant-rate turn with wobble), in a 50 uT field with 0.3 uT noise."""
    if name == "paper":
        # field strength 1 in "scale units": D = diag(scales) maps the unit field to counts
        return simulate(n or 2000, motion="sphere", field_strength=1.0, dip_deg=PAPER_DIP_DEG,
                        declination_deg=PAPER_DECLINATION_DEG, offset=PAPER_OFFSET_COUNTS,
                        distortion=np.diag(PAPER_SCALE_COUNTS), noise_std=1.5 if noise_std is None else noise_std,
                        units="counts", seed=seed)
    if name in ("sphere", "tilt", "turn"):
        return simulate(n or 1000, motion=name, noise_std=0.3 if noise_std is None else noise_std, seed=seed)
    raise InputError(f"unknown scenario {name!r}; use one of {', '.join(SCENARIOS)} "
                     "(the vehicle workflow has its own: see 'compasscal vehicle --help')")
