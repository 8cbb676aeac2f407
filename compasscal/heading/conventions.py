"""Conventions checked against the data: gravity "up", the dip's sign against the model, gyro against compass.

Sensors disagree on axis and sign conventions (one logs the gravity direction instead of specific force, one has
its magnetometer z axis inverted, gyros labelled deg/s are rad/s). These checks turn such a mistake into a warning
that names the option to fix it (``--axes``, ``--accel-axes``, ``--gyro-units``), instead of a wrong heading; a dip
of the wrong sign where the site's inclination is known is refused (every heading is wrong then). The advice names
the flip of what the recording was read with (``--accel-sign``, ``--accel-axes``, ``--axes``), never the option
already given.
"""

from __future__ import annotations

import re

import numpy as np

from ..data.axes import ACCEL_SIGN_KEY, describe_axes, parse_axes
from ..data.calibration import Calibration
from ..data.input_record import recorded_sign
from ..core.errors import InputError
from ..geometry.heading import heading_from_accel, measured_dip_deg
from ..data.recording import Recording

#: a sample counts as "level" when gravity is within this angle of the body z axis
_LEVEL_DEG = 45.0
#: the gyro explains how the calibrated field turns in the body (``kinematic.gyro_agreement``) when what it leaves,
#: over pairs ``kinematic.PAIR_INTERVAL_S`` apart, is at most this share of how far the field turns in the body.
#: Set on the tuning recordings (benchmarks/real/manifest.toml) with auto's fit, and on simulation with the true
#: calibration: correct data 0.025-0.124 (broad_03 0.025, broad_01 0.047, broad_09 0.059, broad_31 0.064, broad_35
#: 0.124, the attached magnet; broad_16 and broad_27 are refused before), simulated sphere and +-20 deg tilt at 8-67
#: Hz 0.013-0.067 with 0.01 rad/s of gyro noise and bias; wrong input 0.91-2.1 (mx, my swapped: broad_03 0.91,
#: broad_01 1.43, broad_09 1.13, broad_31 1.25; rad/s read as deg/s 0.98-1.0; deg/s read as rad/s 1.1-2.1;
#: simulation: a swapped or negated axis 1.36-1.92, the units 0.98-6.4)
#: A constant gyro bias is fitted over the pairs and removed up to kinematic.GYRO_BIAS_MAX_RAD_S (0.05 rad/s): the
#: tuning shares above are the same with it to 0.001 (their fitted biases 0.03-0.22 deg/s), the wrong inputs' too
#: (auto's field with mx, my swapped 0.87-1.24, the units 0.98-2.1); 1 deg/s on simulate's tilt adds 37-61 % to the
#: share as read, 0-9 % once removed. A bias over the cap keeps the rest (reviewer2: 0.33-0.76 on gentle tilts with 0.1-0.2
#: rad/s as read; a warning above 0.5, never a refusal without a convention that mends it); pairs of fewer than
#: choice.CHOICE_MIN_PAIR_STEPS gyro samples are not judged (1 Hz correct data 0.60-0.65), and calibrate says so
#: (``not_checked``)
GYRO_SHARE_MAX = 0.5
#: ... judged only where the field turns in the body by at least this (RMS deg over the pairs): where it hardly
#: turns, the magnetometer's noise (2 sigma / |B| rad per pair, ~0.7 deg at 0.3 uT in 50 uT) and the calibration's
#: error are most of what the gyro leaves even on correct data (simulate's slow level turn: 3.5 deg turned, share
#: 0.19-0.27). The hand-held tuning recordings turn 32-70 deg, simulate's +-20 deg tilt 14
GYRO_TURNED_MIN_DEG = 10.0
#: a convention is named as the cause where correcting it (the gyro rescaled by 57.3, or the field read with the
#: signed permutation of its axes that fits best) leaves at most this share of the residual. Tuning recordings:
#: the wrong units with auto's fit 0.035-0.14 (broad_09's 0.14); mx, my swapped or mz negated, with a sphere fit,
#: 0.034-0.133 for the right permutation, 0.55-1.14 for rescaling; no convention mends broad_27 (a phone vibrating
#: beside the sensor: 0.85-1.0 with a sphere fit, which calibrate refuses); simulation 0.007-0.058 (sphere, tilt)
GYRO_UNITS_GAIN = 0.3
#: how far (deg) a recording's median dip may stray from the model inclination before the dip check warns (a
#: disturbed field, a tilted mount or a wrong --axes); vehicle's mounted-recording check refuses beyond it
DIP_AGREE_DEG = 15.0


def check_conventions(recording: Recording, calibration: Calibration | None = None,
                      expected_inclination_deg: float | None = None,
                      field_body: np.ndarray | None = None, refuse_gyro: bool = False,
                      sensor_frame: bool = False, accel_tilts: bool = True) -> list[str]:
    """Warnings (with a suggested fix) for axis or sign conventions that contradict the data.

    * gravity "up": in a mostly level recording FRD specific force reads z ~ -g; z ~ +g means the accelerometer
      logs the gravity direction instead of specific force, or its z axis points up;
    * dip sign: with the model inclination (the site is known), a measured dip of the opposite sign means the
      magnetometer's z axis is inverted against the accelerometer's, or the accelerometer's sign is wrong: refused
      (InputError naming --accel-sign and --axes), every heading would be wrong. Without a site it is not judged:
      the sign of the dip is then the magnetic hemisphere's (positive north of the dip equator, negative south), and
      nothing here assumes one (heading takes the recording's own median dip as the reference then).
      ``accel_tilts`` False (``heading --tilt level``: the headings do not use the accelerometer): a mirrored dip is
      warned, not refused, since an accelerometer's sign, its likeliest cause, then changes no heading;
    * gyro against magnetometer (``gyro_disagreement``): the calibrated field must turn in the body as the gyro
      says, which a mirrored or swapped axis, or deg/s read as rad/s or the reverse, does not. ``refuse_gyro``:
      raise it as an InputError instead of a warning (``calibrate``: a calibration of such input would be accepted
      and give a wrong heading); the caller relies on the check, so where it cannot judge that is said too
      (``not_checked``: too little rotation, too few gyro samples per pair). ``sensor_frame``: the calibrated field is in the magnetometer's own axes (no
      accelerometer used: none recorded, or --no-accel), where a rotation between magnetometer and gyro is
      legitimate and, to the gyro, a mirror Q looks like the rotation -Q: an axes disagreement there is only a
      warning naming --axes, even with ``refuse_gyro`` (wrong gyro units are refused in any frame).

    ``field_body``: the recording's readings as calibrated (``compute_heading`` passes its own, with the
    interference term applied at the log's current or throttle; ``calibrate`` its fit's, without a Calibration);
    without it the readings are calibrated here by ``calibration``, which a calibration with an interference term
    cannot do (InputError: it needs the signal). Without either, only the gravity check runs.
    """
    out = _gravity_up(recording, calibration)
    if field_body is None:
        if calibration is None or recording.units != calibration.units:
            return out  # compute_heading reports the unit mismatch
        field_body = calibration.apply(recording.mag)
    if recording.accel_mps2 is not None and expected_inclination_deg is not None:
        out.extend(_dip_sign(recording, field_body, expected_inclination_deg, refuse=accel_tilts,
                             calibration=calibration))
    figures = _agreement(recording, field_body)
    found = gyro_disagreement(recording, field_body, figures, sensor_frame)
    if found is None:
        rate_judged, rate = False, list[str]()
        if recording.accel_mps2 is not None and not (figures and figures["turned_deg"] >= GYRO_TURNED_MIN_DEG):
            rate, rate_judged = heading_rate(recording, field_body, recording.accel_mps2)
            out.extend(rate)
        unexplained = unexplained_gyro(figures)
        if unexplained:
            out.append(unexplained)
        # "agreed" only where the heading-rate check ran and warned of nothing (review of gyrofix)
        unchecked = not_checked(figures, rate_judged and not rate) if refuse_gyro else None
        if unchecked:
            out.append(unchecked)
    elif refuse_gyro and not (sensor_frame and figures is not None and _axes_named(figures)):
        raise InputError(found)
    else:
        out.append(found)
    return out


def _gravity_up(recording: Recording, calibration: Calibration | None = None) -> list[str]:
    f = recording.accel_mps2
    if f is None:
        return []
    f = f[np.all(np.isfinite(f), axis=1)]
    if not f.size:
        return []
    norm = np.linalg.norm(f, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        z_share = np.abs(f[:, 2]) / norm
    level = z_share > np.cos(np.radians(_LEVEL_DEG))
    if np.mean(level) > 0.5:
        fz = float(np.median(f[level, 2]))
        if fz > 0:
            return [
                f"the accelerometer reads z = {fz:+.2f} m/s^2 in a mostly level recording; FRD specific force reads "
                f"about -9.8 at rest. Either {_axes_fix(recording)}, or {_sign_fix(recording, 'it', calibration)}"]
    return []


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


def _axes_fix(recording: Recording) -> str:
    """The accelerometer-axes cause and its fix: its z axis the other way from the mapping it was read with, i.e.
    that mapping turned 180 deg about x (frd <-> flu)."""
    mapping = _accel_read_as(recording)[1]
    if np.allclose(mapping, np.eye(3)):
        return "its z axis points up (FLU/ENU sensor: pass --accel-axes flu or enu)"
    given, turned = _frame_name(mapping), _frame_name(np.diag([1.0, -1.0, -1.0]) @ mapping)
    return (f"its z axis points the other way from the mapping it was read with, {given} (--accel-axes, which "
            f"follows --axes when not given): pass --accel-axes {turned}")


def _mag_axes_fix(recording: Recording) -> str:
    """The magnetometer-axes cause of a mirrored dip and its fix, in terms of the mapping it was read with (--axes):
    its z axis the other way, i.e. that mapping turned 180 deg about x (frd <-> flu), the accelerometer kept as read
    (--axes alone would turn it too)."""
    mag, accel = _read_with(recording, "mag"), _frame_name(_read_with(recording, "accel"))
    if np.allclose(mag, np.eye(3)):
        return (f"the magnetometer's z axis is inverted against the accelerometer's (a z-up magnetometer needs --axes "
                f"flu or enu, with --accel-axes {accel} to keep the accelerometer as read)")
    return (f"the magnetometer's z axis points the other way from the mapping it was read with, --axes "
            f"{_frame_name(mag)} (pass --axes {_frame_name(np.diag([1.0, -1.0, -1.0]) @ mag)} --accel-axes {accel}: "
            "--axes alone turns the accelerometer too)")


def _as_given(recording: Recording, reading: str) -> str:
    """The --axes spec of the magnetometer read as ``reading`` ("y,x,z": a signed permutation of its axes as read,
    ``kinematic``'s names) on top of the mapping it was read with: what --axes, which maps the raw columns, must
    say (the bare ``reading`` where none was given); '!' marks a mirror, as parse_axes wants it."""
    mapping = parse_axes(reading, allow_left_handed=True) @ _read_with(recording, "mag")
    return describe_axes(mapping) + ("!" if np.linalg.det(mapping) < 0 else "")


#: how many times closer to the mirror of the site's inclination than to it a measured dip of the opposite sign must
#: be to be refused as a sign error (Berlin with the accelerometer negated: 0.3 against 136 deg)
MIRROR_MARGIN = 3.0
#: ``dip_sign_against``'s findings: the measured dip is the mirror of the expected one (a sign error), or only of the
#: opposite sign (a disturbance near the magnetic equator moves it across zero without mirroring it)
DIP_MIRRORED, DIP_OPPOSITE = "mirrored", "opposite"


def dip_sign_against(measured_dip_deg: float, expected_dip_deg: float) -> str | None:
    """DIP_MIRRORED, DIP_OPPOSITE or None (the sign agrees, or cannot be judged: within 10 deg of the magnetic
    equator the site's sign, within 5 deg the measured one) for a measured dip against the site's (heading's model
    inclination, calibrate's --dip-deg)."""
    if abs(expected_dip_deg) <= 10.0 or abs(measured_dip_deg) <= 5.0 or \
            np.sign(measured_dip_deg) == np.sign(expected_dip_deg):
        return None
    # a sign error mirrors the dip (-I, give or take a disturbance); a disturbance near the magnetic equator moves it
    # across zero without mirroring it (review: a simulated dip +6 deg at Singapore's -12.9 was refused, with
    # advice that would make every heading wrong): refused only where the mirror explains the dip MIRROR_MARGIN
    # times better than the model does, else warned
    mirrored = abs(measured_dip_deg + expected_dip_deg) * MIRROR_MARGIN < abs(measured_dip_deg - expected_dip_deg)
    return DIP_MIRRORED if mirrored else DIP_OPPOSITE


def mirrored_dip_causes(recording: Recording, calibration: Calibration | None = None) -> str:
    """The reading causes of a mirrored dip and their fixes (the accelerometer's sign, the magnetometer's z axis), in
    terms of what ``recording`` was read with (and the sign ``calibration`` records: ``_sign_fix``)."""
    return f"{_sign_fix(recording, 'the accelerometer', calibration)}, or {_mag_axes_fix(recording)}"


def _dip_sign(recording: Recording, field_body: np.ndarray, expected_inclination_deg: float,
              refuse: bool = True, calibration: Calibration | None = None) -> list[str]:
    """Warnings on the dip's sign against the site's model inclination; InputError for a mirrored one where
    ``refuse`` (the accelerometer tilts the headings: ``check_conventions``' ``accel_tilts``)."""
    accel = recording.accel_mps2
    assert accel is not None  # check_conventions calls it only with an accelerometer
    dip = measured_dip_deg(field_body, accel)
    median_dip = float(np.nanmedian(dip)) if np.any(np.isfinite(dip)) else float("nan")
    if not (np.isfinite(median_dip) and abs(expected_inclination_deg) > 10.0):
        return []
    found = dip_sign_against(median_dip, expected_inclination_deg)
    opposite = found is not None
    if found == DIP_OPPOSITE:
        return [f"the measured dip {median_dip:+.1f} deg has the opposite sign of the site's model inclination "
                f"{expected_inclination_deg:+.1f} deg but is not its mirror (a sign error mirrors it): a disturbed "
                "field (near the magnetic equator a small one), a calibration of another sensor, or a sign error "
                "(--accel-sign, the magnetometer's z axis) in a disturbed field"]
    said = (f"the measured dip {median_dip:+.1f} deg has the opposite sign of the site's model inclination "
            f"{expected_inclination_deg:+.1f} deg")
    causes = f"{mirrored_dip_causes(recording, calibration)}, or the site is wrong (--lat is north positive)"
    if opposite and not refuse:
        # level headings take the horizontal field only: the accelerometer's sign changes none of them (review of
        # headsafe: the refusal fired with --tilt level), a magnetometer turned 180 deg about x mirrors them all
        return [f"{said}: the headings (--tilt level) do not use the accelerometer, so its sign does not change them, "
                f"but the dip check flags every sample as disturbed; either {causes}. If it is the magnetometer's, "
                "its y axis is inverted too and every heading is mirrored"]
    if opposite:
        # the site is known, so the sign is too: every heading is wrong (a mirrored tilt compensation), not a warning
        raise InputError(f"{said}, so every heading would be wrong: either {causes}")
    if abs(median_dip - expected_inclination_deg) > DIP_AGREE_DEG:
        return [
            f"the measured dip {median_dip:+.1f} deg differs from the model inclination "
            f"{expected_inclination_deg:+.1f} deg by more than {DIP_AGREE_DEG:g} deg: a disturbed field, a "
            "tilted/misaligned magnetometer, or a wrong --axes/--accel-axes"]
    return []


#: how ``heading_rate``'s mirror finding starts (``vehicle.handedness`` refuses on it)
HEADING_AGAINST_GYRO = "the magnetometer heading turns against the gyro's yaw rate"


def heading_rate(recording: Recording, field_body: np.ndarray, accel: np.ndarray) -> tuple[list[str], bool]:
    """Where ``gyro_disagreement`` cannot judge (a slow level turn: a car), the older check on the heading alone:
    while turning, the gyro's yaw rate and the magnetometer's heading change must agree in sign and size. Returns
    the warnings and whether it judged (the recording turned enough for it)."""
    gyro, t = recording.gyro_rad_s, recording.t_s
    if gyro is None or t is None or len(recording) < 20:
        return [], False
    res = heading_from_accel(field_body, accel)
    ok = ~res.unreliable & np.all(np.isfinite(gyro), axis=1) & np.isfinite(t)
    if np.count_nonzero(ok) < 20:
        return [], False
    th, ph = np.radians(res.pitch_deg[ok]), np.radians(res.roll_deg[ok])
    g = gyro[ok]
    # Euler heading rate from the body rate (ZYX): psi_dot = (q sin(phi) + r cos(phi)) / cos(theta)
    psi_dot = (g[:, 1] * np.sin(ph) + g[:, 2] * np.cos(ph)) / np.cos(th)
    tt = t[ok]
    gyro_heading = np.degrees(np.concatenate([[0.0], np.cumsum(0.5 * (psi_dot[1:] + psi_dot[:-1]) * np.diff(tt))]))
    mag_heading = np.degrees(np.unwrap(np.radians(res.heading_deg[ok])))
    dt = float(np.median(np.diff(tt))) if tt.size > 1 else 0.0
    if not dt > 0:
        return [], False
    # compare increments over ~1 s so that magnetometer noise does not decide the sign
    k = int(max(1, min(round(1.0 / dt), tt.size // 4)))
    d_gyro = gyro_heading[k:] - gyro_heading[:-k]
    d_mag = mag_heading[k:] - mag_heading[:-k]
    turning = np.abs(d_gyro) > 2.0
    if np.count_nonzero(turning) < 10 or abs(gyro_heading[-1] - gyro_heading[0]) + np.ptp(gyro_heading) < 90.0:
        return [], False
    agree = float(np.mean(np.sign(d_gyro[turning]) == np.sign(d_mag[turning])))
    ratio = float(np.median(np.abs(d_mag[turning]) / np.abs(d_gyro[turning])))
    if agree < 0.25:
        return [
            f"{HEADING_AGAINST_GYRO} ({100 * agree:.0f} % of turning samples "
            "agree in sign): one sensor's axes are mirrored or rotated 180 deg against the other's; check --axes "
            "and --accel-axes (the gyro follows --accel-axes)"], True
    if ratio > 20.0 or ratio < 0.05:
        return [
            f"the magnetometer heading changes {ratio:.3g} times as fast as the gyro says: gyro units wrong? "
            "(deg/s read as rad/s is a factor 57.3; pass --gyro-units)"], True
    return [], True


def _agreement(recording: Recording, field_body: np.ndarray) -> dict | None:
    from ..pipeline import kinematic   # here: the pipeline imports this module (its package would be half-made)
    return kinematic.gyro_agreement(recording, field_body)


def gyro_disagreement(recording: Recording, field_body: np.ndarray, figures: dict | None = None,
                      sensor_frame: bool = False) -> str | None:
    """The one-line problem and fix where the gyro does not explain how the calibrated field (``field_body``)
    turns in the body (``kinematic.gyro_agreement``: share above GYRO_SHARE_MAX where the field turns at least
    GYRO_TURNED_MIN_DEG) and a convention mends it (what is left falls to GYRO_UNITS_GAIN of it or less): the
    gyro rescaled by 57.3 (--gyro-units), or the field read with two axes swapped or one negated (mirrored):
    --columns, --axes. Only the mirror is offered: to the gyro its negation (a rotation) turns alike, but read so
    the field's sign is reversed, and the heading with it (reviewer2: swap.csv read negated: full-accel, 0.08 deg
    predicted, 180 deg wrong). ``sensor_frame`` (no accelerometer used: the field in the magnetometer's own axes):
    the magnetometer may as well be mounted turned against the gyro, legitimate there; the message names both
    readings for --axes and says which way each goes. Where neither mends it, the gyro read with two axes swapped or
    one negated (``_gyro_axes``: --columns). None where they agree, the recording cannot tell, or no convention
    mends it (``unexplained_gyro``).
    ``figures``: ``gyro_agreement``'s, where the caller has them."""
    if figures is None:
        figures = _agreement(recording, field_body)
    if figures is None or not _judged(figures):
        return None
    best = min(figures["residual_units_deg"], figures["residual_mapped_deg"])
    if not best <= GYRO_UNITS_GAIN * figures["residual_deg"]:
        return _gyro_axes(recording, field_body, figures)
    said = _said(figures)
    if figures["residual_units_deg"] <= figures["residual_mapped_deg"]:
        slow = figures["units_factor"] > 1   # the gyro read too small: its data are rad/s, read as deg/s
        return (f"{said}; with the gyro {'57.3 times larger' if slow else '57.3 times smaller'} it leaves "
                f"{figures['residual_units_deg']:.3g} deg: its units are wrong, pass --gyro-units "
                f"{'rad/s' if slow else 'deg/s'}")
    read = (f"{said}; read as ({figures['mapped_axes']}) of its present axes, the field leaves "
            f"{figures['residual_mapped_deg']:.3g} deg")
    if sensor_frame:
        return (f"{read}: the magnetometer's axes are turned or mirrored against the gyro's, which the gyro cannot "
                "tell apart. This fit is in the magnetometer's own axes, where a magnetometer mounted turned against "
                "the IMU is legitimate, but its heading is then in those axes: if it is mounted turned, pass --axes "
                f"{_as_given(recording, figures['mapped_axes_turned'])} (its axes in the IMU's); if instead two "
                f"columns are swapped or one axis has the wrong sign, read it as ({figures['mapped_axes']}) "
                f"(--columns, or --axes {_as_given(recording, figures['mapped_axes'])}: the '!' accepts a mirror). "
                f"{accel_kept(recording)} The two readings differ by the field's sign: the wrong one reverses the "
                "heading (180 deg)")
    return (f"{read}: the magnetometer's axes are mirrored against the gyro's (two magnetometer columns swapped or "
            "one axis of the wrong sign; the heading takes the field in the IMU's axes, which the gyro shares); "
            "check --columns "
            f"(mx,my,mz order), --axes (e.g. --axes {_as_given(recording, figures['mapped_axes'])}: the '!' accepts "
            f"a mirror) and --accel-axes (the gyro follows --accel-axes). {accel_kept(recording)}")


def _gyro_axes(recording: Recording, field_body: np.ndarray, figures: dict) -> str | None:
    """The problem and fix where the gyro read by a mirror (``kinematic.gyro_axes_agreement``) leaves at most
    GYRO_UNITS_GAIN of the residual: its columns swapped or an axis negated against the accelerometer's, with which
    it shares the chip (referee L7: broad_03 with gx, gy swapped left 60 deg of 70 turned, read back 2.5). A mirror,
    so no mounting of the magnetometer explains it, in any frame: the caller refuses it (``figures`` marks it)."""
    from ..pipeline import kinematic   # here: see _agreement
    found = kinematic.gyro_axes_agreement(recording, field_body)
    if found is None or not found["residual_gyro_mapped_deg"] <= GYRO_UNITS_GAIN * figures["residual_deg"]:
        return None
    figures.update(found)
    columns = re.sub(r"([xyz])", r"g\1", found["gyro_mapped_axes"])   # "y,x,z" -> "gy,gx,gz"
    return (f"{_said(figures)}; with the gyro read as ({columns}) of its axes as read (after --accel-axes) it leaves "
            f"{found['residual_gyro_mapped_deg']:.3g} deg: the gyro's axes are mirrored against the magnetometer's "
            "and the accelerometer's (two gyro columns swapped or one of the wrong sign); check --columns (the "
            "gx,gy,gz order) or the logger's gyro axes")


def accel_kept(recording: Recording) -> str:
    """--axes alone sets --accel-axes too (``data.axes.remap``), which would turn the gyro with the magnetometer:
    the --accel-axes that keeps the IMU's axes as they were read."""
    return (f"Give --accel-axes as well ({_frame_name(_read_with(recording, 'accel'))} if the IMU's axes are right as "
            "read): without it --axes turns the accelerometer and gyro too.")


def _axes_named(figures: dict) -> bool:
    """Whether ``gyro_disagreement`` named the magnetometer's axes (not the gyro's units or axes) as the cause."""
    return "gyro_mapped_axes" not in figures and not figures["residual_units_deg"] <= figures["residual_mapped_deg"]


def unexplained_gyro(figures: dict | None) -> str | None:
    """A warning where the gyro does not explain how the calibrated field turns and no convention mends it
    (``gyro_disagreement`` names those): a disturbed field or a calibration that does not hold, not an option."""
    if figures is None or not _judged(figures):
        return None
    return (f"{_said(figures)}, and neither other gyro units nor swapped or negated magnetometer axes mend it: a "
            "disturbed field or a calibration that does not hold for these data")


def not_checked(figures: dict | None, rate_judged: bool = False) -> str | None:
    """The one line saying the gyro-against-magnetometer check could not judge (``_judged``'s guards) and why:
    pairs of fewer than ``choice.CHOICE_MIN_PAIR_STEPS`` gyro samples, or a field turning less than
    GYRO_TURNED_MIN_DEG in the body. None where it judged, or where there is no usable gyro (``figures`` None).
    ``rate_judged``: the heading-rate check (``heading_rate``) ran instead and agreed, which the line then says."""
    from ..pipeline.choice import CHOICE_MIN_PAIR_STEPS   # here: see _agreement
    if figures is None:
        return None
    pair = f"{figures['pair_interval_s']:g}-s pairs"
    if figures.get("pair_steps", CHOICE_MIN_PAIR_STEPS) < CHOICE_MIN_PAIR_STEPS:
        why = (f"too few gyro samples per pair (each of the {pair} spans {figures['pair_steps']} gyro step(s), at "
               f"least {CHOICE_MIN_PAIR_STEPS} needed: below that the integration's error, not the sensors, decides; "
               "log the gyro faster)")
    elif not figures["turned_deg"] >= GYRO_TURNED_MIN_DEG:
        why = (f"too little rotation (the field turns {figures['turned_deg']:.3g} deg RMS in the body over {pair}, at "
               f"least {GYRO_TURNED_MIN_DEG:g} needed: the magnetometer's noise would decide; turn the sensor faster)")
    else:
        return None
    rate = ("; only the coarser heading-rate check (yaw rate against the heading's change) ran, and agreed"
            if rate_judged else "")
    return f"gyro against magnetometer (mirrored or swapped axes, wrong gyro units) not checked: {why}{rate}"


def _judged(figures: dict | None) -> bool:
    """Whether the figures judge the sensors as disagreeing: the share above GYRO_SHARE_MAX where the field turns
    at least GYRO_TURNED_MIN_DEG, and each pair integrates at least ``choice.CHOICE_MIN_PAIR_STEPS`` gyro samples
    (the model choice's own guard: at 1 Hz correct simulated data leave 0.60-0.65, at 2.5 Hz 0.30-0.36, reviewer2;
    the integration error, not the sensors, is what the gyro leaves there)."""
    from ..pipeline.choice import CHOICE_MIN_PAIR_STEPS   # here: see _agreement
    return figures is not None and figures["turned_deg"] >= GYRO_TURNED_MIN_DEG and \
        figures["share"] > GYRO_SHARE_MAX and figures.get("pair_steps", CHOICE_MIN_PAIR_STEPS) >= CHOICE_MIN_PAIR_STEPS


def _said(figures: dict) -> str:
    return (f"the gyro does not explain how the magnetometer's field turns: over pairs of readings "
            f"{figures['pair_interval_s']:g} s apart the field turns {figures['turned_deg']:.3g} deg (RMS) in the "
            f"body and, carried by the gyro, still {figures['residual_deg']:.3g} deg ({figures['share']:.0%}; "
            f"agreeing sensors leave at most {GYRO_SHARE_MAX:.0%})")


__all__ = ["HEADING_AGAINST_GYRO", "GYRO_SHARE_MAX", "GYRO_TURNED_MIN_DEG", "GYRO_UNITS_GAIN", "check_conventions",
           "gyro_disagreement", "heading_rate", "accel_kept", "not_checked", "unexplained_gyro", "DIP_MIRRORED",
           "DIP_OPPOSITE", "dip_sign_against", "mirrored_dip_causes"]
