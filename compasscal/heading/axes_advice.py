"""The fixes the convention checks (``heading.conventions``) name for a mirrored dip or gravity "up", in terms of
what the recording was read with (--axes, --accel-axes, --accel-sign). Where a calibration records the mapping and
sign its readings were read with, the recorded-axes check (``cli.axes_check``) refuses readings read otherwise, so
a fix that changes them is named together with the recalibration it needs, as one command: the change alone would
be refused, and that refusal's fix (the recorded mapping) would bring the check back. Apart from
``heading.conventions`` by meaning and size."""

from __future__ import annotations

import shlex

import numpy as np

from ..core.errors import InputError
from ..data.axes import ACCEL_SIGN_KEY, describe_axes, parse_axes
from ..data.calibration import Calibration, Frame
from ..data.input_record import recorded_sign
from ..data.provenance import recorded_axes
from ..data.recording import Recording

#: a sample counts as "level" when gravity is within this angle of the body z axis
_LEVEL_DEG = 45.0

def _read_with(recording: Recording, sensor: str) -> np.ndarray:
    """The mapping the ``sensor``'s ("mag", "accel") axes were read with (--axes, --accel-axes, which follows
    --axes; ``data.axes.remap`` records them); identity where none was."""
    axes = recording.metadata.get("axes")
    try:
        return parse_axes(axes.get(sensor) if isinstance(axes, dict) else None, allow_left_handed=True)
    except InputError:
        return np.eye(3)


def _accel_read_as(recording: Recording) -> tuple[bool, np.ndarray]:
    """Whether the accelerometer was negated on reading (--accel-sign gravity, ``data.axes.as_specific_force``) and
    the mapping its axes were read with (--accel-axes, which follows --axes; ``data.axes.remap``)."""
    return recording.metadata.get(ACCEL_SIGN_KEY) == "gravity", _read_with(recording, "accel")


def _sign_fix(recording: Recording, subject: str = "it", calibration: Calibration | None = None) -> str:
    """The accelerometer-sign cause and its fix: the flip of the --accel-sign the recording was read with; with a
    ``calibration`` that records the sign its readings were read with, which refuses readings read with another
    (``cli.axes_check``), that flip and a new calibration with it: the flip alone would be refused, and the refusal's
    fix (the calibration's sign) would bring this check back."""
    negated = _accel_read_as(recording)[0]
    stored = None if calibration is None else recorded_sign(calibration.metadata)
    if stored is not None:
        flip, cause = (("drop --accel-sign gravity here and recalibrate without it", "logs specific force after "
                        "all, which --accel-sign gravity negated") if negated else
                       ("pass --accel-sign gravity here and recalibrate with it", "logs the gravity direction "
                        "instead of specific force"))
        return (f"{subject} {cause}: {flip} (recalibrate these readings, or others logged as they are, not ones logged "
                "the other way; the calibration records the accelerometer sign its readings were read with, and "
                "refuses readings read with another)")
    if negated:
        return (f"{subject} logs specific force after all, which --accel-sign gravity negated (drop --accel-sign "
                "gravity: the default reads it as logged)")
    return (f"{subject} logs the gravity direction instead of specific force (pass --accel-sign gravity: it negates "
            "the accelerometer only, the gyro is not affected)")


#: where a sensor axis points in body FRD -> its letter in an axis spec (``data.axes.parse_axes``)
_LETTERS: dict[tuple[int, ...], str] = {(1, 0, 0): "f", (-1, 0, 0): "b", (0, 1, 0): "r", (0, -1, 0): "l",
                                        (0, 0, 1): "d", (0, 0, -1): "u"}


def _frame_name(mapping: np.ndarray) -> str:
    """An axis mapping's frame name (``flu``): where each sensor axis points, column by column."""
    name = "".join(_LETTERS[tuple(int(round(v)) for v in mapping[:, j])] for j in range(3))
    return name + ("!" if np.linalg.det(mapping) < 0 else "")   # a mirror is accepted only so (parse_axes)


#: a mapping turned 180 deg about body x (frd <-> flu); and the sensor's z column negated (a mirror)
_TURNED, _Z_NEGATED = np.diag([1.0, -1.0, -1.0]), np.diag([1.0, 1.0, -1.0])


def _axes_fix(recording: Recording, calibration: Calibration | None = None) -> str:
    """The accelerometer-axes cause and its fix: its z axis the other way from the mapping it was read with, i.e.
    that mapping turned 180 deg about x (frd <-> flu); with a ``calibration`` that records its mapping, fitted again
    with it (``_recalibrate``)."""
    mapping = _accel_read_as(recording)[1]
    if _needs_recalibration(calibration):
        options = f"--axes {_frame_name(_read_with(recording, 'mag'))} --accel-axes {_frame_name(_TURNED @ mapping)}"
        return f"its z axis points the other way from the mapping it was read with: {_recalibrate(recording, options)}"
    if np.allclose(mapping, np.eye(3)):
        return "its z axis points up (FLU/ENU sensor: pass --accel-axes flu or enu)"
    return (f"its z axis points the other way from the mapping it was read with, {_frame_name(mapping)} "
            f"(--accel-axes, which follows --axes when not given): pass --accel-axes {_frame_name(_TURNED @ mapping)}")


def _mag_axes_fix(recording: Recording, calibration: Calibration | None = None) -> str:
    """The magnetometer-axes cause of a mirrored dip and its fix, in terms of the mapping it was read with (--axes),
    the accelerometer kept as read (--axes alone would turn it too): that mapping turned 180 deg about x (frd <->
    flu: a z-up magnetometer), or, for a ``calibration`` in the accelerometer's frame fitted with this mapping (it
    records it), its z column negated: that fit's rotation takes up any turn of the magnetometer, so a dip it leaves
    mirrored is a mirror (refitted with a turned mapping it fits to the same mirror). With a calibration that
    records its mapping the fix is a recalibration with the new one (``_recalibrate``)."""
    mag, accel = _read_with(recording, "mag"), _read_with(recording, "accel")
    if calibration is not None and calibration.frame == Frame.ACCELEROMETER and _needs_recalibration(calibration):
        options = f"--axes {_frame_name(mag @ _Z_NEGATED)} --accel-axes {_frame_name(accel)}"
        return ("the magnetometer's z axis is inverted against the accelerometer's (a mirror: the calibration's "
                "rotation into the accelerometer's axes takes up any turn of the magnetometer, not a mirror): "
                + _recalibrate(recording, options))
    options = f"--axes {_frame_name(_TURNED @ mag)} --accel-axes {_frame_name(accel)}"
    said = ("the magnetometer's z axis is inverted against the accelerometer's (a z-up magnetometer)"
            if np.allclose(mag, np.eye(3)) else
            "the magnetometer's z axis points the other way from the mapping it was read with, --axes "
            f"{_frame_name(mag)}")
    if _needs_recalibration(calibration):
        return f"{said}: {_recalibrate(recording, options)}"
    if np.allclose(mag, np.eye(3)):
        return (f"the magnetometer's z axis is inverted against the accelerometer's (a z-up magnetometer needs --axes "
                f"flu or enu, with --accel-axes {_frame_name(accel)} to keep the accelerometer as read)")
    return f"{said} (pass {options}: --axes alone turns the accelerometer too)"


def _needs_recalibration(calibration: Calibration | None) -> bool:
    """Whether a new mapping needs a new calibration: one that records the mapping its readings were read with
    (``cli.axes_check`` refuses readings read otherwise; they were fitted with the mapping in use). A calibration
    that records none (an older file, or one made otherwise) is not known to be fitted with it: the mapping that
    mends the readings, as they were read, is named alone."""
    return calibration is not None and recorded_axes(calibration.metadata) is not None


def _recalibrate(recording: Recording, options: str) -> str:
    """The one fix where a calibration is in use (``_needs_recalibration``): the calibrate command that fits these
    readings again with ``options`` (and the accelerometer sign they were read with), then the same options here.
    Passed here alone they are refused, and that refusal's fix (the recorded mapping) brings this check back."""
    source = recording.source if recording.source and recording.source != "-" else "RECORDING"
    sign = " --accel-sign gravity" if _accel_read_as(recording)[0] else ""
    return (f"recalibrate with {options} and read with them here: compasscal calibrate {shlex.quote(source)} "
            f"{_quoted(options)}{sign} -o CAL.json (your other options as before), then this command with that "
            f"CAL.json and {_quoted(options)}{sign} (a new mapping alone is refused: the calibration records the "
            "one it was fitted with)")


def _quoted(options: str) -> str:
    """Options as a shell takes them ('!' is the shell's history expansion in an interactive bash)."""
    return " ".join(shlex.quote(word) for word in options.split())


def _as_given(recording: Recording, reading: str) -> str:
    """The --axes spec of the magnetometer read as ``reading`` ("y,x,z": a signed permutation of its axes as read,
    ``kinematic``'s names) on top of the mapping it was read with: what --axes, which maps the raw columns, must
    say (the bare ``reading`` where none was given); '!' marks a mirror, as parse_axes wants it."""
    mapping = parse_axes(reading, allow_left_handed=True) @ _read_with(recording, "mag")
    return describe_axes(mapping) + ("!" if np.linalg.det(mapping) < 0 else "")


def mirrored_dip_causes(recording: Recording, calibration: Calibration | None = None) -> str:
    """The reading causes of a mirrored dip and their fixes (the accelerometer's sign, the magnetometer's z axis), in
    terms of what ``recording`` was read with (and the sign ``calibration`` records: ``_sign_fix``). Where a mostly
    level recording's accelerometer reads z ~ -g (specific force in FRD, as read), its sign is no cause: the
    magnetometer's is the one fix (its sign flipped would make the gravity check warn, and its fix lead back)."""
    mag = _mag_axes_fix(recording, calibration)
    fz = level_accel_z(recording)
    if fz is not None and fz < 0:
        return (f"{mag} (the accelerometer's sign is right: it reads z = {fz:+.2f} m/s^2 in this mostly level "
                "recording, as specific force in FRD does)")
    return f"{_sign_fix(recording, 'the accelerometer', calibration)}, or {mag}"


def level_accel_z(recording: Recording) -> float | None:
    """The median accelerometer z (m/s^2) over the level samples (gravity within _LEVEL_DEG of the body z axis) of a
    recording that is mostly level (more than half of them), else None: at rest FRD specific force reads -9.8."""
    f = recording.accel_mps2
    if f is None:
        return None
    f = f[np.all(np.isfinite(f), axis=1)]
    if not f.size:
        return None
    with np.errstate(invalid="ignore", divide="ignore"):
        level = np.abs(f[:, 2]) / np.linalg.norm(f, axis=1) > np.cos(np.radians(_LEVEL_DEG))
    return float(np.median(f[level, 2])) if np.mean(level) > 0.5 else None


def accel_kept(recording: Recording) -> str:
    """--axes alone sets --accel-axes too (``data.axes.remap``), which would turn the gyro with the magnetometer:
    the --accel-axes that keeps the IMU's axes as they were read."""
    return (f"Give --accel-axes as well ({_frame_name(_read_with(recording, 'accel'))} if the IMU's axes are right as "
            "read): without it --axes turns the accelerometer and gyro too.")
