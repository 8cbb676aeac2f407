"""What an autopilot with a symmetric matrix and an orientation parameter can be given, and what it accepts.

``autopilot_form`` splits compasscal's ``W (raw - o)`` into the firmware's pieces (see ``compasscal.export``);
``check_autopilot_form`` refuses what the firmware itself would reject and warns about what it would flag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..data.calibration import Calibration
from ..core.errors import ExportError
from ..geomag import automatic_model
from ..geomag import field as geomag_field
from ..geometry.ellipsoid import raw_field_radius
from ..geometry.orientations import rotation_heading_cost_deg
from ..core.limits import DEFAULT_DIP_DEG, EARTH_FIELD_UT
from ..data.provenance import read_provenance
from ..core.units import normalise_unit, physical_unit_ut, unit_to_ut
from .options import ExportOptions, below_resolution_as_zero, unit_factor
from .firmware_input import firmware_input
from .rotation import (FirmwareRotation, PredictedErrorRefused, RotationLossError, calibration_dip_deg as _dip_of,
                       describe_loss, plan_rotation, written_error)

#: heuristic (not an autopilot limit) shared by every autopilot format: a scale matrix this far from identity
#: usually means the raw unit or the field strength the fit was scaled to is wrong
_IDENTITY_DIAG = (0.8, 1.2)
_IDENTITY_OFFDIAG = 0.2


@dataclass(frozen=True)
class AutopilotForm:
    """What an autopilot with a symmetric matrix and a rotation parameter can be given, in ``unit``."""

    offset: np.ndarray        # o in the frame the firmware corrects in (its own sign convention: the writer)
    matrix: np.ndarray        # the symmetric matrix in that frame
    unit: str
    field_strength: float     # |firmware output| in ``unit``
    rotation: FirmwareRotation
    field_source: str         # where the field strength comes from (fitted radius or geomagnetic model)
    source: Calibration       # the calibration of the firmware's raw input the form was made from
    unit_factor: float        # source units -> ``unit``
    output_scale: float = 1.0  # the firmware's output / compasscal's (field strength rescaled to the model's)
    notes: list[str] = field(default_factory=list)

    @property
    def rotation_deg(self) -> float:
        return self.rotation.lost_deg

    @property
    def heading_cost_deg(self) -> float:
        return self.rotation.heading_cost_deg


def heading_cost(w: np.ndarray, s: np.ndarray, dip_deg: float, n_yaw: int = 3600) -> float:
    """Worst |heading(S (m - o)) - heading(W (m - o))| (deg) over every yaw at level flight (W = R S).

    ``S (m - o) = R^T c`` with ``c = W (m - o)`` compasscal's calibrated body-frame field, so this is the heading
    cost of the error rotation R^T (``compasscal.geometry.orientations.rotation_heading_cost_deg``).
    """
    r_t = np.linalg.solve(s.T, w.T)  # (W S^-1)^T = R^T, exact also when S is nearly singular in one axis
    return rotation_heading_cost_deg(r_t, dip_deg, n_yaw)


def _site_field(cal: Calibration, target_unit: str) -> tuple[float | None, str]:
    """The geomagnetic model's intensity at the calibration's recorded site, in ``target_unit`` (None without one,
    or when the fit's field strength already is the model's, as a flight fit's is)."""
    if isinstance(cal.metadata.get("flight"), dict):
        return None, ("the geomagnetic model's field along the flight's track, which the flight fit was made "
                      "against (no rescaling needed)")
    site = (read_provenance(cal.metadata) or {}).get("site")
    if not isinstance(site, dict) or not all(k in site for k in ("lat_deg", "lon_deg", "date")):
        return None, ("the fitted field strength (the calibration file records no site; with one, the geomagnetic "
                      "model's intensity there is used, as ArduPilot's fix_radius does)")
    # the model the site names, else WMM2025 in its window and IGRF-14 before it, as flight and heading choose
    model = site.get("model") or automatic_model(site["date"])[0]
    f = geomag_field(site["lat_deg"], site["lon_deg"], site.get("alt_km", 0.0), site["date"], model=model)
    total_ut = float(np.asarray(f.total_nT)) * 1e-3
    where = (f"{model.upper()} intensity {total_ut:.2f} uT at the calibration's site "
             f"({site['lat_deg']:.4f}, {site['lon_deg']:.4f}, {site['date']})")
    return total_ut / physical_unit_ut(target_unit), where


def autopilot_form(cal: Calibration, target_unit: str, counts_per_gauss: float | None, *, label: str,
                   correction_frame: str, options: ExportOptions = ExportOptions(),
                   custom_param: str = "") -> AutopilotForm:
    """The firmware form of ``cal`` in ``target_unit``: S and o in the frame the firmware corrects in
    (``correction_frame`` "sensor" for PX4, "body" for ArduPilot), the rotation it applies, and what is lost.

    Raises RotationLossError when the unexpressed rotation costs more than ``options.max_heading_error_deg``
    (unless ``options.allow_rotation_loss``).
    """
    k = unit_factor(cal, target_unit, counts_per_gauss)
    dip_known = _dip_of(cal)
    dip = DEFAULT_DIP_DEG if dip_known is None else dip_known
    source = firmware_input(cal, "ardupilot" if correction_frame == "body" else "px4", options.max_heading_error_deg,
                            options.allow_rotation_loss)
    cal = source.cal
    rot, s = plan_rotation(cal.matrix, source.rotatable, options.rotation, dip, source.fixed_reason)
    if rot.custom_rpy_deg is not None:   # float noise (-7e-15 deg) written as 0, as every parameter
        roll, pitch, yaw = (float(a) for a in below_resolution_as_zero(
            np.asarray(rot.custom_rpy_deg), 180.0))   # at an Euler angle's largest magnitude
        rot = replace(rot, custom_rpy_deg=(roll, pitch, yaw))
    offset = cal.offset * k
    strength = float(cal.field_strength) * k
    model_strength, field_source = _site_field(cal, target_unit)
    scale = 1.0
    if model_strength is not None:
        # the fit's radius is only the scale it was normalised to; the firmware's field should be Earth's there
        scale = model_strength / strength
        s = s * scale
        strength = model_strength
    notes: list[str] = list(source.notes)
    notes += judge_written(cal, rot, options, label, custom_param)
    if correction_frame == "body":
        # ArduPilot corrects after rotating: M (E raw + OFS) = E S (raw - o) with M = E S E^T, OFS = -E o
        offset = rot.matrix @ offset
        s = rot.matrix @ s @ rot.matrix.T
        s = 0.5 * (s + s.T)
    elif correction_frame != "sensor":
        raise ValueError(f"correction_frame must be 'sensor' or 'body', not {correction_frame!r}")
    # float noise (1e-24 where an entry is 0 but for rounding) written as 0: options.below_resolution_as_zero
    offset = below_resolution_as_zero(offset, strength)
    s = below_resolution_as_zero(s, float(np.max(np.abs(s))))
    return AutopilotForm(offset=offset, matrix=s, unit=normalise_unit(target_unit), field_strength=strength,
                         rotation=rot, field_source=field_source, source=cal, unit_factor=k, output_scale=scale,
                         notes=notes)


def judge_written(cal: Calibration, rot: FirmwareRotation, options: ExportOptions, label: str,
                  custom_param: str) -> list[str]:
    """--max-heading-error's one rule: it judges what the firmware will apply, the calibration's own stated error
    (level, without its lag part) with what the file drops (``rotation.written_error``, in quadrature), whether or not
    anything is dropped: above the limit nothing is written (RotationLossError, PredictedErrorRefused for the stated
    error alone; exit 3). --allow-rotation-loss waives
    the drop's part (stated in the file), never the calibration's own: a calibration accepted at a higher limit
    (calibrate/flight --max-heading-error 5) is exported at that limit too, for the firmware applies that error.
    Returns the notes saying what is dropped and what it costs."""
    written = written_error(cal, rot)
    limit = options.max_heading_error_deg
    dropped = rot.heading_cost_deg > 0.0
    text = f"{describe_loss(rot, label)}; {written.describe()}" if dropped else ""
    if written.stated_deg is not None and written.stated_deg > limit:
        lag = f", without its lag's {written.lag_deg:.2f} deg" if written.lag_deg else ""
        need = math.ceil((written.combined_deg if dropped and not options.allow_rotation_loss
                          else written.stated_deg) * 100) / 100
        raise PredictedErrorRefused(
            f"{label}: the calibration's own predicted heading error {written.stated_deg:.2f} deg (level, 1 sigma"
            f"{lag}) is above --max-heading-error {limit:g} deg{'; ' + text if dropped else ''}; nothing written: "
            f"the firmware would apply that error; a calibration accepted at a higher limit (calibrate or flight "
            f"--max-heading-error) needs it here too (--max-heading-error {need:g} or more), "
            "or recalibrate with better coverage", need)
    if not dropped:
        return []
    # custom angles drop nothing: the fix where the firmware can take them
    fix = "" if rot.mode == "keep" else f"set {custom_param} (--rotation custom)"
    within = written.combined_deg <= limit
    if not within and not options.allow_rotation_loss:
        raise RotationLossError(f"{text}: more than --max-heading-error {limit:g} deg; nothing written: "
                                f"{fix + ', ' if fix else ''}raise --max-heading-error, or pass --allow-rotation-loss "
                                "to write it anyway")
    return [f"{text} ({'within --max-heading-error' if within else 'written anyway: --allow-rotation-loss'})"
            + (f"; to carry it exactly {fix}" if fix else "")]


@dataclass(frozen=True)
class AutopilotLimits:
    """What an autopilot itself accepts, in its own unit (see ARDUPILOT_LIMITS / PX4_LIMITS for the sources)."""

    label: str
    unit: str
    diag_range: tuple[float, float] | None   # refused unless lo < diag < hi
    offdiag_max: float | None                # refused unless |offdiag| < this
    offset_max: float                        # |offset| limit, in ``unit``
    offset_refused: bool                     # True: the autopilot rejects it; False: it only warns
    offset_norm: bool                        # True: compared with the vector length, else with each axis
    offset_source: str
    scale_source: str
    # refused unless lo <= the raw field's radius < hi (``geometry.ellipsoid.raw_field_radius``, in ``unit``);
    # None: not checked
    radius_range: tuple[float, float] | None = None
    radius_source: str = ""


#: ArduPilot CompassCalibrator::fit_acceptable (diag 0.2..5, |offdiag| < 1, each |offset| < COMPASS_OFFS_MAX) and
#: AP_Arming's compass pre-arm check (|offsets| > COMPASS_OFFS_MAX: "Compass offsets too high"); OFFS_MAX default 1800
ARDUPILOT_LIMITS = AutopilotLimits(
    label="ArduPilot", unit="mGauss", diag_range=(0.2, 5.0), offdiag_max=1.0, offset_max=1800.0,
    offset_refused=True, offset_norm=True,
    offset_source="COMPASS_OFFS_MAX (default 1800 mGauss; the pre-arm check fails with 'Compass offsets too high')",
    scale_source="CompassCalibrator::fit_acceptable")

#: PX4 src/modules/commander/mag_calibration.cpp check_calibration_result (PX4-Autopilot, the 2013-2020 file: lines
#: ~171-224): non-finite values are an error (~190), a sphere radius outside 0.2 <= r < 0.7 gauss is an error
#: ("Retry calibration (mag %u sphere radius invalid)", ~197; "earth field between 0.25 and 0.65 Gauss"), a
#: non-positive diagonal an error (~207), each |offset| > MAG_MAX_OFFSET_LEN 1.3 gauss only a warning ("mag with
#: large offsets", ~219-222: the sensor may saturate). The radius is the sphere it fits to the raw readings before
#: its ellipsoid, so its scale matrix is near identity; a calibration implying a raw field outside that range is one
#: PX4's calibrator would never produce. sensor_calibration/Magnetometer.cpp loads CAL_MAGn_* without range checks
PX4_LIMITS = AutopilotLimits(
    label="PX4", unit="gauss", diag_range=(0.0, math.inf), offdiag_max=None, offset_max=1.3,
    offset_refused=False, offset_norm=False,
    offset_source="MAG_MAX_OFFSET_LEN 1.3 gauss (mag_calibration.cpp: 'mag with large offsets', it may saturate)",
    scale_source="mag_calibration.cpp check_calibration_result (scale must be positive)",
    radius_range=(0.2, 0.7),
    radius_source="mag_calibration.cpp check_calibration_result: 'sphere radius invalid' outside 0.2-0.7 gauss")


def _offset_size(offset: np.ndarray, limits: AutopilotLimits) -> float:
    """The offset's size as ``limits`` judge it: the vector's length, or its largest axis."""
    return float(np.linalg.norm(offset)) if limits.offset_norm else float(np.max(np.abs(offset)))


def _raw_radius_outside(matrix: np.ndarray, field_strength: float, limits: AutopilotLimits) -> float | None:
    """The raw field's radius when ``limits`` check it and it is outside their range, else None."""
    if limits.radius_range is None:
        return None
    lo, hi = limits.radius_range
    # a mirrored S is no sphere PX4's calibrator fits: refused as one of infinite radius
    radius = raw_field_radius(matrix, field_strength) if np.linalg.det(matrix) > 0.0 else math.inf
    return None if lo <= radius < hi else radius


def radius_refusal(matrix: np.ndarray, field_strength: float, limits: AutopilotLimits) -> str | None:
    """Why the autopilot's calibrator would reject the raw field's radius ``matrix`` and ``field_strength`` imply
    (``limits.radius_range``, PX4's sphere-radius check), or None."""
    radius = _raw_radius_outside(matrix, field_strength, limits)
    return None if radius is None else _radius_text(radius, field_strength, limits)


def _radius_text(radius: float, field_strength: float, limits: AutopilotLimits) -> str:
    """``radius_refusal``'s sentence for the raw radius ``radius`` (outside ``limits.radius_range``)."""
    assert limits.radius_range is not None   # checked: a radius is outside it
    lo, hi = limits.radius_range
    return (f"{limits.label} would reject this calibration: it implies raw readings of radius {radius:.3g} "
            f"{limits.unit} (field {field_strength:.3g} / scale det^(1/3)), outside {lo:g}-{hi:g} "
            f"{limits.unit} ({limits.radius_source}); check --units / --counts-per-gauss (near the range's ends: "
            "a strong-field site or a sensor whose gain reads high; PX4's own calibration would refuse it too)")


def autopilot_refusal(matrix: np.ndarray, offset: np.ndarray, field_strength: float,
                      limits: AutopilotLimits) -> str | None:
    """Why the autopilot would reject the calibration ``S = matrix``, ``o = offset``, output ``field_strength``
    (all in ``limits.unit``), or None: the one rule of the export and of the benchmarks' peers."""
    s, o = np.asarray(matrix, dtype=float), np.asarray(offset, dtype=float)
    dia, odi, name = np.diag(s), s[np.triu_indices(3, 1)], limits.label
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(o)) and math.isfinite(field_strength)):
        return f"{name}: the exported parameters are not all finite; recalibrate"
    if limits.diag_range is not None:
        lo, hi = limits.diag_range
        if np.any(dia <= lo) or np.any(dia >= hi):
            return (f"{name} would reject this calibration: diagonal {np.round(dia, 4).tolist()} outside "
                    f"{lo:g} < diag < {hi:g} ({limits.scale_source}); check --units / --counts-per-gauss")
    if limits.offdiag_max is not None and np.any(np.abs(odi) >= limits.offdiag_max):
        return (f"{name} would reject this calibration: off-diagonal {np.round(odi, 4).tolist()} not "
                f"|offdiag| < {limits.offdiag_max:g} ({limits.scale_source})")
    outside = radius_refusal(s, field_strength, limits)
    if outside is not None:
        return outside
    size = _offset_size(o, limits)
    if limits.offset_refused and size > limits.offset_max:
        return (f"{name} would reject this calibration: offsets {np.round(o, 1).tolist()} {limits.unit} (length "
                f"{size:.0f}) exceed {limits.offset_source}; check --counts-per-gauss / --units or move the sensor")
    return None


#: the export option that writes a calibration whose raw radius PX4's calibrator rejects (``radius_refusal``)
ALLOW_RADIUS_FLAG = "--allow-radius-out-of-range"
#: what ALLOW_RADIUS_FLAG still refuses, in gauss: the raw radius of Earth's field (core.limits.EARTH_FIELD_UT,
#: 15-100 uT) at a raw gain off by up to 2x either way; beyond it the readings' unit is wrong, not the site or gain
OVERRIDE_RADIUS_GAUSS = (EARTH_FIELD_UT[0] / 100.0 / 2.0, EARTH_FIELD_UT[1] / 100.0 * 2.0)


def check_autopilot_form(form: AutopilotForm, limits: AutopilotLimits, allow_radius: bool = False) -> list[str]:
    """The one sanity check of every autopilot export: refuse what the autopilot itself would reject (ExportError
    naming the limit, ``autopilot_refusal``), return warnings for what it would flag and for a matrix far from
    identity. ``allow_radius``: a raw radius its calibrator rejects (``radius_refusal``) is written with a warning
    saying so: the calibrator's check, not the firmware's parameter loader (PX4 loads any positive scale)."""
    s, o = form.matrix, form.offset
    name = limits.label
    notes: list[str] = []
    why = autopilot_refusal(s, o, form.field_strength, replace(limits, radius_range=None))   # all but the radius
    if why is not None:
        raise ExportError(why)
    radius = _raw_radius_outside(s, form.field_strength, limits)
    if radius is not None and not math.isfinite(radius):
        raise ExportError(f"{_radius_text(radius, form.field_strength, limits)}: the scale matrix is mirrored or "
                          "singular, which no override writes; check the calibration's --axes mapping")
    if (radius is not None and allow_radius and limits.unit == "gauss"
            and not OVERRIDE_RADIUS_GAUSS[0] <= radius <= OVERRIDE_RADIUS_GAUSS[1]):
        raise ExportError(f"{_radius_text(radius, form.field_strength, limits)}, and beyond what {ALLOW_RADIUS_FLAG} "
                          f"writes ({OVERRIDE_RADIUS_GAUSS[0]:g}-{OVERRIDE_RADIUS_GAUSS[1]:g} gauss, Earth's field at a "
                          "raw gain within 2x): the readings' unit is wrong; check --units or --counts-per-gauss")
    if radius is not None and not allow_radius:
        raise ExportError(f"{_radius_text(radius, form.field_strength, limits)}; nothing written: {name}'s parameter "
                          f"loader takes any positive scale, so to write it anyway pass {ALLOW_RADIUS_FLAG}")
    if radius is not None:
        assert limits.radius_range is not None   # a radius outside it
        notes.append(f"{name}'s own calibrator would have rejected this calibration, written anyway "
                     f"({ALLOW_RADIUS_FLAG}): it implies raw readings of radius {radius:.3g} {limits.unit}, outside "
                     f"{limits.radius_range[0]:g}-{limits.radius_range[1]:g} {limits.unit} ({limits.radius_source}); "
                     f"{name} loads the parameters as they are (sensor_calibration/Magnetometer.cpp: any positive "
                     "scale)")
    dia = np.diag(s)
    odi = s[np.triu_indices(3, 1)]
    size = _offset_size(o, limits)
    if size > limits.offset_max:
        what = (f"offsets {np.round(o, 1).tolist()} {limits.unit} (length {size:.0f})" if limits.offset_norm
                else f"offsets {np.round(o, 4).tolist()} {limits.unit}")
        notes.append(f"{name}: {what} exceed {limits.offset_source}; check --counts-per-gauss / --units or move "
                     "the sensor")
    if (np.any(dia < _IDENTITY_DIAG[0]) or np.any(dia > _IDENTITY_DIAG[1])
            or np.any(np.abs(odi) > _IDENTITY_OFFDIAG)):
        notes.append(f"{name}: scale diagonal {np.round(dia, 4).tolist()} / off-diagonal {np.round(odi, 4).tolist()} "
                     f"are far from identity (diagonal outside {_IDENTITY_DIAG[0]}..{_IDENTITY_DIAG[1]} or "
                     f"|off-diagonal| > {_IDENTITY_OFFDIAG}); the raw data's unit may be wrong (check --units / "
                     "--counts-per-gauss) or the field strength the fit was scaled to")
    return notes
