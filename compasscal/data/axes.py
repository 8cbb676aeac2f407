"""Axis conventions, made explicit: map a sensor's axes to body FRD and catch wrong conventions with a hint.

Inside compasscal every vector is in body FRD (x forward, y right, z down) and the navigation frame is NED. A sensor
whose axes differ (phones and many breakout boards are ENU/FLU; accelerometers differ in sign) is mapped with a
signed permutation ``M``: ``v_body = M @ v_sensor``. ``parse_axes`` accepts

* a frame name of three letters, one per sensor axis x, y, z, naming where that axis points on the vehicle:
  f/b (forward/back), r/l (right/left), d/u (down/up), or as a vehicle's local frame n/s (=f/b), e/w (=r/l):
  ``frd`` = ``ned`` (identity), ``flu`` = ``nwu`` (x forward, y left, z up), ``enu`` = ``rfu`` (x right, y forward,
  z up), ``rbd``, ...;
* an explicit list saying which signed sensor axis each body axis is: ``x,-y,-z`` (body x = sensor x, body y =
  -sensor y, body z = -sensor z, i.e. flu), ``y,x,-z`` (enu).

A mapping must be a proper rotation (det +1). A mirrored (left-handed) mapping is refused with a hint, because it
almost always means one sign is wrong; append ``!`` (``x,y,-z!``) to accept it for a sensor that really is
left-handed.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from ..core.errors import InputError
from .recording import Recording

#: where each letter's sensor axis points, in body FRD
_DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "f": (1, 0, 0), "b": (-1, 0, 0), "r": (0, 1, 0), "l": (0, -1, 0), "d": (0, 0, 1), "u": (0, 0, -1),
    "n": (1, 0, 0), "s": (-1, 0, 0), "e": (0, 1, 0), "w": (0, -1, 0),
}
_IDENTITY_NAMES = ("", "frd", "ned", "body", "identity", "none", "x,y,z")
_EXPLICIT = re.compile(r"^\s*([+-]?)\s*([xyz])\s*$")


def parse_axes(spec: str | np.ndarray | None, *, allow_left_handed: bool = False) -> np.ndarray:
    """The 3x3 signed permutation ``M`` with ``v_body_frd = M @ v_sensor`` for an axis spec (see module doc).

    A 3x3 array is accepted as is (validated). Raises InputError naming the problem for anything else.
    """
    if spec is None:
        return np.eye(3)
    if not isinstance(spec, str):
        M = np.asarray(spec, dtype=np.float64)
        if M.shape != (3, 3):
            raise InputError(f"an axis mapping must be 3x3, got shape {M.shape}")
        return _validate(M, str(spec), allow_left_handed)
    text = spec.strip().lower().replace(" ", "")
    if text.endswith("!"):
        allow_left_handed, text = True, text[:-1]
    if text in _IDENTITY_NAMES:
        return np.eye(3)
    if "," in text:
        parts = text.split(",")
        if len(parts) != 3:
            raise InputError(f"axis spec {spec!r}: give three signed sensor axes, e.g. 'x,-y,-z'")
        M = np.zeros((3, 3))
        for body_axis, part in enumerate(parts):
            m = _EXPLICIT.match(part)
            if not m:
                raise InputError(f"axis spec {spec!r}: {part!r} is not a signed sensor axis (x, -x, y, ...)")
            M[body_axis, "xyz".index(m.group(2))] = -1.0 if m.group(1) == "-" else 1.0
        if sorted(np.nonzero(M)[1].tolist()) != [0, 1, 2]:
            raise InputError(f"axis spec {spec!r}: each of x, y, z must appear exactly once")
        return _validate(M, spec, allow_left_handed)
    if len(text) == 3 and all(c in _DIRECTIONS for c in text):
        # column i: where sensor axis i points in the body frame
        M = np.array([_DIRECTIONS[c] for c in text], dtype=np.float64).T
        if np.count_nonzero(np.abs(M).sum(axis=1)) != 3 or abs(round(np.linalg.det(M))) != 1:
            raise InputError(f"axis spec {spec!r}: two sensor axes point the same way (each of forward/back, "
                             "right/left, down/up must appear once)")
        return _validate(M, spec, allow_left_handed)
    raise InputError(f"unknown axis spec {spec!r}: use a frame name (frd, flu, enu, nwu, rfu, ...) or an explicit "
                     "list like 'x,-y,-z'")


def _validate(M: np.ndarray, spec: str, allow_left_handed: bool) -> np.ndarray:
    if not np.allclose(M @ M.T, np.eye(3), atol=1e-9):
        raise InputError(f"axis mapping {spec!r} is not orthonormal")
    det = float(np.linalg.det(M))
    if det < 0 and not allow_left_handed:
        raise InputError(
            f"axis mapping {spec!r} is left-handed (a mirror image, det -1): one axis sign is almost certainly wrong "
            "(e.g. 'x,y,-z' should be 'x,-y,-z' for a z-up/y-left sensor). If the sensor really is left-handed, "
            f"append '!': '{spec}!'")
    return M


def describe_axes(M: np.ndarray) -> str:
    """The explicit form ``'x,-y,-z'`` of a signed permutation."""
    parts = []
    for row in np.asarray(M):
        j = int(np.argmax(np.abs(row)))
        parts.append(("-" if row[j] < 0 else "") + "xyz"[j])
    return ",".join(parts)


def in_body(values: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Rows of sensor vectors ``values`` (N, 3) in body axes, ``M @ v`` each (``parse_axes``' mapping). A signed
    permutation (every axis spec) moves and negates columns: a NaN or inf cell stays where its axis goes, as it was
    (a product would spread inf * 0 = NaN to the row, with numpy's raw "invalid value" warning); any other rotation
    is multiplied out, a non-finite cell making its row NaN (dropped as such by the cleaning)."""
    v = np.asarray(values, dtype=np.float64)
    M = np.asarray(M, dtype=np.float64)
    column = np.argmax(np.abs(M), axis=1)
    sign = M[np.arange(3), column]
    if np.array_equal(np.abs(sign), np.ones(3)) and np.count_nonzero(M) == 3:
        return v[:, column] * sign
    with np.errstate(invalid="ignore"):
        return v @ M.T


#: the ``Recording.metadata`` key of the axes a reader gave (its ``metadata["axes"]``, which ``remap`` replaces with
#: the mapping applied)
READER_AXES_KEY = "reader_axes"


def remap(recording: Recording, mag_axes: str | np.ndarray | None = None,
          accel_axes: str | np.ndarray | None = None) -> Recording:
    """A recording with its magnetometer, accelerometer and gyro in body FRD.

    ``accel_axes`` defaults to ``mag_axes``; the gyro follows the accelerometer (same chip). A calibration fitted on
    remapped data applies to data remapped the same way.
    """
    if accel_axes is None:
        accel_axes = mag_axes
    M_mag = parse_axes(mag_axes)
    M_acc = parse_axes(accel_axes)
    accel = None if recording.accel_mps2 is None else in_body(recording.accel_mps2, M_acc)
    gyro = None if recording.gyro_rad_s is None else in_body(recording.gyro_rad_s, M_acc)
    metadata = dict(recording.metadata)
    if isinstance(metadata.get("axes"), str):   # the reader's own axes ("frd", "sensor", "flu"), kept for provenance
        metadata.setdefault(READER_AXES_KEY, metadata["axes"])
    metadata["axes"] = {"mag": describe_axes(M_mag), "accel": describe_axes(M_acc)}
    return dataclasses.replace(recording, mag=in_body(recording.mag, M_mag), accel_mps2=accel, gyro_rad_s=gyro,
                               metadata=metadata)




__all__ = ["parse_axes", "describe_axes", "in_body", "remap", "READER_AXES_KEY", "ACCEL_SIGNS", "ACCEL_SIGN_KEY", "accel_sign_factor",
           "as_specific_force", "to_body"]


#: what an accelerometer logs: specific force (reads about -g along body down at rest, the FRD convention every
#: part of compasscal assumes) or the gravity direction (the opposite sign, some IMU drivers)
ACCEL_SIGNS = ("specific-force", "gravity")


def accel_sign_factor(accel_sign: str = "specific-force") -> float:
    """What an accelerometer that logs ``accel_sign`` is multiplied by to read specific force: -1 for the gravity
    direction, +1 for specific force (``as_specific_force``; ``compasscal live`` applies it to each batch)."""
    if accel_sign not in ACCEL_SIGNS:
        raise InputError(f"accelerometer sign {accel_sign!r}: use one of {', '.join(ACCEL_SIGNS)}")
    return -1.0 if accel_sign == "gravity" else 1.0


def as_specific_force(recording: Recording, accel_sign: str = "specific-force") -> Recording:
    """The recording with its accelerometer as specific force: ``accel_sign="gravity"`` negates the accelerometer
    only (the gyro measures rotation, which does not change sign with the accelerometer's convention)."""
    if accel_sign_factor(accel_sign) > 0 or recording.accel_mps2 is None:
        return recording
    # recorded: a convention check that finds the sign wrong must advise undoing this, not doing it
    return dataclasses.replace(recording, accel_mps2=-recording.accel_mps2,
                               metadata={**recording.metadata, ACCEL_SIGN_KEY: accel_sign})


#: the ``Recording.metadata`` key of an accelerometer negated on reading (``as_specific_force``)
ACCEL_SIGN_KEY = "accel_sign"


def to_body(recording: Recording, mag_axes: str | None = None, accel_axes: str | None = None,
            accel_sign: str = "specific-force") -> Recording:
    """The recording as every command reads one (--axes, --accel-axes, --accel-sign): its axes mapped to body FRD
    (``remap``, where a mapping is given) and its accelerometer as specific force (``as_specific_force``)."""
    if mag_axes or accel_axes:
        recording = remap(recording, mag_axes=mag_axes, accel_axes=accel_axes)
    return as_specific_force(recording, accel_sign)

