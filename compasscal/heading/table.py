"""The heading of a whole recording: tilt source, site and date, true heading with its uncertainty, disturbances.

``compute_heading(recording, calibration, ...)`` applies a calibration, picks pitch and roll (per sample from the
accelerometer, one mean level frame for a ground vehicle, or level), evaluates the geomagnetic model where and when
the recording was made (arguments first, then the log's GPS fix) and flags samples whose field strength or dip says
the field is disturbed. The maths (paper eqs. 1-4) is ``compasscal.geometry.heading``.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..data.calibration import Calibration
from ..data.provenance import EXTRACTED_LOG, FINGERPRINT, read_provenance, recording_fingerprint
from .calibration_dip import against_calibration_dip
from .conventions import check_conventions
from .signal import apply_signal
from .tilt_source import (TILT_CHOICES, accel_tilt_cost, down_from_pitch_roll, heading_from_down,
                          predicted_calibration_error, level_frame_spread_deg, resolve_tilt,
                          unreliable_tilt_reasons as _unreliable)
from ..core.errors import FitRefused, InputError
from ..geomag import AUTO_MODELS, automatic_model
from ..geomag import field as geomag_field
from ..geometry.attitude import pitch_roll_from_accel, tilt_from_pitch_roll_deg, wrap360
from ..estimators.gravity import LEVEL_FRAME_TILT_PERCENTILE, prepare, turn_gravity
from ..geometry.heading import GIMBAL_LIMIT_DEG, heading_from_accel, measured_dip_deg, tilt_compensated_heading, true_heading
from ..core.limits import DYNAMIC_SHARE
from ..data.preprocess import STATIC_ACCEL_TOLERANCE, STATIC_GYRO_RAD_S, quasi_static_mask, recording_gravity
from ..data.recording import Recording, site_from_gps
from ..data.unit_factor import require_readings_unit
from ..core.units import STANDARD_GRAVITY_MPS2, convert_field, unit_to_ut

#: a specific force further than this from g is not a tilt measurement (acceleration, free fall, bad scale).
ACCEL_TOLERANCE_PCT = 5.0
FIELD_TOLERANCE_PCT = 5.0
#: where pitch and roll come from (see compute_heading)
TILT_SOURCES = TILT_CHOICES    # the one list (tilt_source), the CLI's choices too
#: one level frame is refused for a recording whose quasi-static samples tilt more than this (90th percentile):
#: (a car circling at 0.2 g shows ~7 deg; a sensor really tilting 10 deg would be off by ~17 deg of heading)
MEAN_FRAME_MAX_TILT_DEG = 12.0
DIP_TOLERANCE_DEG = 5.0
#: what the share of disturbed samples is, in the summary and on the heading page: stated, not judged. Neither
#: ``heading`` nor its page refuses on it: a refusal from half on refused every BROAD trial with its site given,
#: correct input included (indoors in Berlin they read 0.87-0.91 of IGRF's field, the dip within 3 deg), and on the
#: tuning recordings (``python benchmarks/heading_disturbed.py``) the share does not separate good recordings from
#: bad (undisturbed broad_01: 43.4 %, stationary-magnet broad_31: 5.1 %), while the disturbed samples have 0.87-17x
#: the RMS heading error of the others: the per-sample flags are what to act on
DISTURBED_MEANING = ("the share is stated, not judged: the flagged samples' headings are the ones not to trust, "
                     "whatever their share")


@dataclass(frozen=True)
class HeadingTable:
    """Per-sample heading of a recording with its disturbance indicators and summary figures."""

    heading_mag_deg: np.ndarray
    pitch_deg: np.ndarray
    roll_deg: np.ndarray
    #: |b| / expected field (the model's total field in the calibration's units, else calibration.field_strength)
    field_ratio: np.ndarray
    #: measured dip - reference dip (model inclination, else the recording's median dip); NaN without accelerometer
    dip_error_deg: np.ndarray
    disturbed: np.ndarray
    unreliable: np.ndarray
    t_s: np.ndarray | None = None
    #: None when location or date is unknown
    heading_true_deg: np.ndarray | None = None
    #: 1-sigma of the true heading per sample: RSS of the calibration's predicted error and the model's declination
    #: uncertainty; None when there is no true heading
    heading_true_uncertainty_deg: np.ndarray | None = None
    declination_deg: float | None = None
    declination_uncertainty_deg: float | None = None
    inclination_deg: float | None = None
    #: the field |b| is compared with, in ``field_units``
    expected_field: float = float("nan")
    expected_field_source: str = ""
    field_units: str = ""
    reference_dip_deg: float | None = None
    reference_dip_source: str = ""
    level_assumed: bool = False
    #: the tilt source applied ("attitude", "accel", "mean", "level"), and what --tilt accel costs where a better
    #: one exists (RMS heading difference from it, deg; ``tilt_source.accel_tilt_cost``), else None
    tilt: str = "accel"
    tilt_heading_error_deg: float | None = None
    #: the calibration's predicted heading error at this recording's tilt (deg), None if the calibration has none
    calibration_heading_error_deg: float | None = None
    #: summary 1-sigma of the true heading (deg) at the recording's median tilt
    heading_true_uncertainty_summary_deg: float | None = None
    model: str | None = None
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    thresholds: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.heading_mag_deg.shape[0])

    @property
    def disturbed_fraction(self) -> float:
        return float(np.mean(self.disturbed)) if len(self) else 0.0

    @property
    def unreliable_fraction(self) -> float:
        return float(np.mean(self.unreliable)) if len(self) else 0.0

    def columns(self) -> dict[str, np.ndarray]:
        """The per-sample columns for ``compasscal.io.write_table`` (flags as 0/1)."""
        out: dict[str, np.ndarray] = {}
        if self.t_s is not None:
            out["t"] = self.t_s
        # 6 decimals (well inside a CSV's 9 digits) so that 359.99999999 is written as 0, never as "360"
        out["heading_mag_deg"] = wrap360(np.round(self.heading_mag_deg, 6))
        if self.heading_true_deg is not None:
            out["heading_true_deg"] = wrap360(np.round(self.heading_true_deg, 6))
        out["pitch_deg"] = self.pitch_deg
        out["roll_deg"] = self.roll_deg
        out["field_ratio"] = self.field_ratio
        out["dip_error_deg"] = self.dip_error_deg
        out["disturbed"] = self.disturbed.astype(np.float64)
        out["unreliable"] = self.unreliable.astype(np.float64)
        if self.heading_true_uncertainty_deg is not None:
            out["heading_true_uncertainty_deg"] = self.heading_true_uncertainty_deg
        return out

    def disturbed_meaning(self) -> str | None:
        """What the disturbed samples mean (the summary's "disturbed share" line, the heading page's verdict box):
        which check flags them and, where the field check flags most of them while the dip agrees with the site's
        model, that the field there differs from the model's. None with no sample disturbed."""
        n = len(self)
        if not n or not self.disturbed.any():
            return None
        field_tol = self.thresholds.get("field_tolerance_pct", FIELD_TOLERANCE_PCT)
        dip_tol = self.thresholds.get("dip_tolerance_deg", DIP_TOLERANCE_DEG)
        with np.errstate(invalid="ignore"):
            by_field = (np.abs(self.field_ratio - 1.0) > field_tol / 100.0) | ~np.isfinite(self.field_ratio)
            by_dip = np.abs(self.dip_error_deg) > dip_tol
        ratio = float(np.nanmedian(self.field_ratio)) if np.any(np.isfinite(self.field_ratio)) else float("nan")
        has_dip = bool(np.any(np.isfinite(self.dip_error_deg)))
        dip_error = float(np.nanmedian(self.dip_error_deg)) if has_dip else float("nan")
        parts = [f"by the field check in {100 * float(np.mean(by_field)):.1f} % (median ratio {ratio:.3f})"]
        if has_dip:
            parts.append(f"by the dip check in {100 * float(np.mean(by_dip)):.1f} % (median error {dip_error:+.2f} deg)")
        text = f"{100 * self.disturbed_fraction:.1f} % of the samples, flagged {' and '.join(parts)}; {DISTURBED_MEANING}"
        modelled = self.expected_field_source.endswith("total field")
        if modelled and np.mean(by_field) >= 0.5 and has_dip and abs(dip_error) <= dip_tol:
            text += (f". The field reads {ratio:.3f} of the model's in most samples while the median dip agrees with "
                     "the model's within the tolerance: the field "
                     "where the recording was made (indoors, a building's steel: correct BROAD recordings read "
                     "0.87-0.91 of IGRF's) or the calibration's scale, not a disturbance that moves; where the site's "
                     "field is known to differ, a wider --field-tolerance-pct un-flags them knowingly")
        return text

    def summary_lines(self) -> list[str]:
        """Human-readable summary (what the CLI prints)."""
        lines = [f"samples: {len(self)}"]
        if self.declination_deg is not None:
            unc = self.declination_uncertainty_deg
            unc_text = f" +- {unc:.2f}" if unc is not None and math.isfinite(unc) else ""
            lines.append(f"declination ({self.model}): {self.declination_deg:+.2f}{unc_text} deg (east positive); "
                         f"inclination {self.inclination_deg:+.2f} deg")
        else:
            lines.append("declination: unknown (no location/date): magnetic heading only")
        if self.calibration_heading_error_deg is not None:
            lines.append(f"calibration's predicted heading error at this tilt: {self.calibration_heading_error_deg:.2f} deg")
        if self.heading_true_uncertainty_summary_deg is not None:
            parts = ("calibration + tilt + declination, RSS" if self.tilt_heading_error_deg is not None
                     else "calibration + declination, RSS" if self.calibration_heading_error_deg is not None
                     else "declination only: the calibration predicts no heading error, so this is a lower bound")
            lines.append(f"true-heading uncertainty (1 sigma, {parts}): "
                         f"{self.heading_true_uncertainty_summary_deg:.2f} deg")
        lines.append(f"expected field: {self.expected_field:.6g} {self.field_units} ({self.expected_field_source}); "
                     f"median field ratio {np.nanmedian(self.field_ratio):.4f}")
        if self.reference_dip_deg is not None:
            lines.append(f"reference dip: {self.reference_dip_deg:+.2f} deg ({self.reference_dip_source}); "
                         f"median dip error {np.nanmedian(self.dip_error_deg):+.2f} deg")
        tol = self.thresholds
        lines.append(f"disturbed samples (|field ratio - 1| > {tol.get('field_tolerance_pct', float('nan')):g} % or "
                     f"|dip error| > {tol.get('dip_tolerance_deg', float('nan')):g} deg): "
                     f"{int(np.sum(self.disturbed))} ({100 * self.disturbed_fraction:.1f} %)")
        meaning = self.disturbed_meaning()
        if meaning:
            lines.append(f"disturbed share: {meaning}")
        lines.append(f"unreliable samples (pitch near +-90 deg, weak horizontal field, accelerating): "
                     f"{int(np.sum(self.unreliable))} ({100 * self.unreliable_fraction:.1f} %)")
        lines.extend(f"note: {n}" for n in self.notes)
        lines.extend(f"warning: {w}" for w in self.warnings)
        return lines


def calibration_warnings(calibration: Calibration, recording: Recording) -> list[str]:
    """The calibration file's warnings, labelled as its fit's: they describe the recording it was fitted to (named,
    and said to be another one, where the fingerprints tell), not this run."""
    if not calibration.warnings:
        return []
    meta = calibration.metadata or {}
    flight = meta.get("flight")
    fitted = meta.get("source") or (flight.get("source") if isinstance(flight, dict) else None)
    name = f" of {Path(str(fitted)).name}" if fitted else ""
    prov = read_provenance(meta) or {}
    theirs = prov.get(FINGERPRINT)
    # hashed only where there is one to compare with
    ours = ((recording.metadata or {}).get(FINGERPRINT) or recording_fingerprint(recording.source)) if theirs else None
    # a table `extract` wrote, its sidecar accepted, is its log's readings: that log's fingerprint is the sidecar's
    extracted = (recording.metadata or {}).get(EXTRACTED_LOG)
    log = extracted.get("metadata") if isinstance(extracted, dict) else None
    of_log = log.get(FINGERPRINT) if isinstance(log, dict) and theirs else None
    # a fit of a table `extract` wrote carries its source log's fingerprint and the table's path (review of headsafe)
    table = prov.get("extracted_table")
    def matches(found) -> bool:
        return bool(theirs and isinstance(found, dict) and theirs.get("sha256") == found.get("sha256"))

    same = matches(ours) or bool(
        table and recording.source and Path(str(table)).resolve() == Path(str(recording.source)).resolve())
    label = ("the calibration's fit (of this recording)" if same else
             f"the calibration's fit{name} (the log this table was extracted from: these readings)" if matches(of_log)
             else
             f"the calibration's fit{name} (another recording: about that one)" if theirs and ours else
             f"the calibration's fit{name}")
    return [f"{label}: {w}" for w in calibration.warnings]


def _scalar(value: Any) -> float:
    return float(np.mean(np.asarray(value, dtype=np.float64)))


def _heading_with_tilt(recording: Recording, field_body: np.ndarray, tilt: str, level_assumed: bool,
                       gimbal_limit_deg: float, accel_tolerance_pct: float, notes: list[str], warnings_: list[str],
                       attitude_down: np.ndarray | None = None):
    """The magnetic heading with pitch and roll from the chosen source (see ``compute_heading``'s ``tilt``)."""
    n = len(recording)
    if tilt == "attitude":
        if attitude_down is None:
            raise InputError("--tilt attitude needs a log with an attitude (ArduPilot ATT/AHR2/XKQ, PX4 "
                             "vehicle_attitude); this recording has none: use --tilt accel or --tilt mean")
        res = heading_from_down(field_body, attitude_down, gimbal_limit_deg)
    elif level_assumed:
        res = tilt_compensated_heading(field_body, np.zeros(n), np.zeros(n), gimbal_limit_deg=gimbal_limit_deg)
        notes.append(("no accelerometer: " if not recording.has_accel else "")
                     + "the sensor is assumed level (pitch = roll = 0); any tilt is a heading error")
    elif tilt == "mean":
        # the same level frame the vehicle workflow uses: quasi-static samples taken while not turning
        prepared = prepare("turn", recording)
        assert prepared is not None  # prepared from a recording
        frame = turn_gravity(prepared, "mean")
        if frame.mode != "mean level frame":
            raise InputError("--tilt mean needs quasi-static accelerometer samples; the recording has none")
        spread = level_frame_spread_deg(prepared, frame.frame[2])
        if spread > MEAN_FRAME_MAX_TILT_DEG:
            raise FitRefused(f"--tilt mean is for a vehicle that stays near level, but "
                             f"{100 - LEVEL_FRAME_TILT_PERCENTILE:g}% of this recording's quasi-static samples "
                             f"not turning tilt more than {spread:.0f} deg from the mean frame: use --tilt accel")
        pitch, roll = pitch_roll_from_accel(-frame.frame[2])
        res = tilt_compensated_heading(field_body, np.full(n, float(pitch)), np.full(n, float(roll)),
                                       gimbal_limit_deg=gimbal_limit_deg)
        notes.append(f"tilt: one level frame for the whole recording (pitch {float(pitch):+.2f}, roll "
                     f"{float(roll):+.2f} deg, from {frame.n_frame} quasi-static samples)")
    else:
        # |f| is judged against the recording's own g, as the calibration judged it (scale errors are common)
        g = recording_gravity(recording)
        assert recording.accel_mps2 is not None  # not level_assumed: there is an accelerometer
        res = heading_from_accel(field_body, recording.accel_mps2, gimbal_limit_deg=gimbal_limit_deg,
                                 accel_tolerance_pct=accel_tolerance_pct,
                                 gravity=g if math.isfinite(g) else STANDARD_GRAVITY_MPS2)

        moving = 1.0 - float(np.mean(quasi_static_mask(recording))) if n else 0.0
        if moving > DYNAMIC_SHARE and attitude_down is None:
            warnings_.append(f"{100 * moving:.0f}% of samples are not quasi-static (|accel| within "
                             f"{100 * STATIC_ACCEL_TOLERANCE:g} % of the recording's g and turning slower than "
                             f"{STATIC_GYRO_RAD_S:g} rad/s), so their tilt is uncertain: on a ground "
                             "vehicle use --tilt mean (one level frame)")
    return res


def _field_model_at_site(recording: Recording, lat_deg, lon_deg, alt_km, date, model: str,
                         allow_extrapolation: bool, notes: list[str], warnings_: list[str]):
    """The geomagnetic model where and when the recording was made (arguments first, then the log's GPS fix), or
    None when the location or date is unknown (said in the notes); and the model's name (``auto``: WMM2025 in its
    window, else IGRF-14, as ``flight`` chooses: ``geomag.automatic_model``)."""
    lat_deg, lon_deg, alt_km, date, _ = site_from_gps(lat_deg, lon_deg, alt_km, date, recording.gps)
    if date is None and lat_deg is not None and lon_deg is not None:
        date = _dt.datetime.now(_dt.timezone.utc).date()
        warnings_.append(f"no date given and none in the log: the field model is evaluated for today ({date}); "
                         "give --date for an old recording (declination changes by up to ~0.2 deg a year)")
    geo = None
    if lat_deg is not None and lon_deg is not None and date is not None:
        if model == "auto":
            model, why = automatic_model(date)
            notes += [why] if why else []
        geo = geomag_field(float(lat_deg), float(lon_deg), float(alt_km), date, model=model,
                           allow_extrapolation=allow_extrapolation)
    elif lat_deg is not None or lon_deg is not None or date is not None:
        missing = [name for name, v in (("latitude", lat_deg), ("longitude", lon_deg), ("date", date)) if v is None]
        notes.append(f"no true heading: {', '.join(missing)} unknown")
    return geo, AUTO_MODELS[0] if model == "auto" else model


def _in_calibration_units(recording: Recording, calibration: Calibration, notes: list[str]) -> np.ndarray:
    """The recording's readings in the calibration's units (converted when both are physical)."""
    if recording.units == calibration.units:
        return recording.mag
    if unit_to_ut(recording.units) is None or unit_to_ut(calibration.units) is None:
        raise InputError(f"the recording is in {recording.units} but the calibration in {calibration.units}; "
                         "pass --units to read the recording in the calibration's unit")
    notes.append(f"recording converted from {recording.units} to the calibration's {calibration.units}")
    return convert_field(recording.mag, recording.units, calibration.units)


def _site_angles(geo, warnings_: list[str]) -> tuple[float | None, float | None, float | None]:
    """(declination, its uncertainty, inclination) in deg from the field model, with its zone warnings; Nones
    without a model."""
    if geo is None:
        return None, None, None
    declination = _scalar(geo.declination_deg)
    inclination = _scalar(geo.inclination_deg)
    dec_unc = _scalar(getattr(geo, "declination_uncertainty_deg", float("nan")))
    if bool(np.any(getattr(geo, "blackout", False))):
        warnings_.append("the location is in the model's blackout zone (horizontal field < 2000 nT): "
                         "compass heading is unreliable there")
    elif bool(np.any(getattr(geo, "caution", False))):
        warnings_.append("the location is in the model's caution zone (horizontal field < 6000 nT): "
                         "compass heading degrades there")
    return declination, dec_unc, inclination


def _expected_field(calibration: Calibration, geo, model: str, field_tolerance_pct: float,
                    warnings_: list[str]) -> tuple[float, str]:
    """The field |b| is compared with, in the calibration's units, and where it comes from: the model's total
    field when the calibration is in physical units, else the calibration's field strength."""
    units = calibration.units
    if geo is None or unit_to_ut(units) is None:
        return (float(calibration.field_strength),
                "calibration field strength" + (" (counts)" if unit_to_ut(units) is None else ""))
    expected = float(convert_field(_scalar(geo.total_nT), "nT", units))
    if calibration.field_strength > 0 and abs(calibration.field_strength / expected - 1) > field_tolerance_pct / 100:
        warnings_.append(f"the calibration's field strength {calibration.field_strength:.6g} {units} differs from "
                         f"the model's {expected:.6g} {units} by more than {field_tolerance_pct:g} %: calibrated "
                         "elsewhere, or a scale error")
    return expected, f"{model} total field"


def _dip_error(recording: Recording, field_body: np.ndarray, inclination: float | None, model: str,
               notes: list[str], force: np.ndarray | None) -> tuple[np.ndarray, float | None, str]:
    """Measured dip minus the reference dip (the model's inclination, else the recording's median dip) per
    sample, the reference and its source; NaN without a tilt. ``force``: the specific force of the tilt applied
    (a mean frame's, an attitude's: the accelerometer's would flag a car's turns), else the accelerometer's."""
    force = recording.accel_mps2 if force is None else force
    if force is None:
        notes.append("no accelerometer: dip (disturbance indicator) not measurable")
        return np.full(len(recording), np.nan), None, ""
    dip = measured_dip_deg(field_body, force)
    if inclination is not None:
        return dip - inclination, inclination, f"{model} inclination"
    reference = float(np.nanmedian(dip)) if np.any(np.isfinite(dip)) else float("nan")
    return dip - reference, reference, "median measured dip (no model)"


def _true_heading(res, calibration: Calibration, declination: float | None, dec_unc: float | None,
                  notes: list[str]) -> tuple[np.ndarray | None, np.ndarray | None, float | None, float | None]:
    """(true heading, its 1-sigma per sample, the calibration's predicted error at the median tilt, the summary
    1-sigma): the calibration's predicted error at each sample's tilt and the declination's, RSS."""
    n = res.heading_deg.shape[0]
    heading_true = true_unc = None
    cal_err_summary = unc_summary = None
    tilt_angle_deg = tilt_from_pitch_roll_deg(res.pitch_deg, res.roll_deg)
    cal_err = predicted_calibration_error(calibration, tilt_angle_deg)
    if cal_err is not None:
        cal_err_summary = float(np.nanmedian(cal_err)) if n else None
    else:
        notes.append("the calibration carries no predicted heading error: the true-heading uncertainty counts the "
                     "declination only")
    if declination is not None:
        heading_true = true_heading(res.heading_deg, declination)
        dec_term = dec_unc if dec_unc is not None and math.isfinite(dec_unc) else 0.0
        cal_term = cal_err if cal_err is not None else np.zeros(n)
        true_unc = np.hypot(cal_term, dec_term)
        unc_summary = float(math.hypot(cal_err_summary or 0.0, dec_term))
    return heading_true, true_unc, cal_err_summary, unc_summary


def compute_heading(recording: Recording, calibration: Calibration, *, lat_deg: float | None = None,
                    lon_deg: float | None = None, alt_km: float | None = None, date: Any = None,
                    model: str = "auto", field_tolerance_pct: float = FIELD_TOLERANCE_PCT,
                    dip_tolerance_deg: float = DIP_TOLERANCE_DEG, accel_tolerance_pct: float = ACCEL_TOLERANCE_PCT,
                    gimbal_limit_deg: float = GIMBAL_LIMIT_DEG, check: bool = True,
                    allow_extrapolation: bool = False, tilt: str = "accel",
                    signal: np.ndarray | str | None = None,
                    attitude_down: np.ndarray | None = None) -> HeadingTable:
    """Per-sample magnetic (and, with location and date, true) heading of a recording in body FRD axes.

    Pitch and roll come from the accelerometer (quasi-static: samples whose |f| is more than
    ``accel_tolerance_pct`` from g are flagged unreliable); with no accelerometer the recording is assumed level
    (and the table says so). Location and date default to the recording's GPS fix. ``disturbed`` marks samples
    whose |b| differs from the expected field by more than ``field_tolerance_pct`` or whose dip differs from the
    reference dip by more than ``dip_tolerance_deg``. ``check`` adds ``compasscal.heading.conventions.check_conventions`` warnings.
    ``tilt``: "auto" (``tilt_source.resolve_tilt``: the logged attitude, a mean frame for a calibration that found
    per-sample tilt unreliable, else the accelerometer), "attitude" (``attitude_down``, the body's down per sample
    from a log's attitude), "accel" (pitch/roll per sample), "mean" (one level frame from the mean specific force of the
    quasi-static samples: better on a ground vehicle, whose accelerations fake tilt) or "level" (pitch = roll = 0).
    ``signal``: the current (A) or throttle per sample, required by a calibration with an interference term
    (``compasscal.heading.signal.heading_signal`` reads it from the recording's log as ``flight`` does), or
    ``"zero"`` to apply the term at zero (said in the warnings); the notes say how the term was applied.
    """
    if tilt not in TILT_SOURCES:
        raise InputError(f"unknown tilt source {tilt!r}; use one of {', '.join(TILT_SOURCES)}")
    notes: list[str] = []
    warnings_: list[str] = calibration_warnings(calibration, recording)
    field_body = apply_signal(calibration, _in_calibration_units(recording, calibration, notes), signal, notes,
                              warnings_)
    if calibration.frame == "sensor" and recording.has_accel:
        notes.append("calibration frame is 'sensor': a magnetometer-accelerometer misalignment is not corrected")

    n = len(recording)
    requested = tilt
    tilt, why = resolve_tilt(tilt, attitude_down is not None, calibration, recording.has_accel)
    notes += [why] if why else []
    level_assumed = tilt != "attitude" and (not recording.has_accel or tilt == "level")
    res = _heading_with_tilt(recording, field_body, tilt, level_assumed, gimbal_limit_deg, accel_tolerance_pct,
                             notes, warnings_, attitude_down)
    tilt_cost = None
    better = "attitude" if attitude_down is not None else "mean" if _unreliable(calibration) else None
    if requested == "accel" and recording.has_accel and better:
        try:
            better_res = _heading_with_tilt(recording, field_body, better, False, gimbal_limit_deg,
                                            accel_tolerance_pct, [], [], attitude_down)
        except (FitRefused, InputError):
            better_res = None   # no mean frame to compare with: nothing measured, nothing stated
        if better_res is not None:
            tilt_cost, off = accel_tilt_cost(res, better_res, better, warnings_)
            res = replace(res, unreliable=res.unreliable | off)

    # ---- where and when: explicit arguments first, then the log's GPS fix
    geo, model = _field_model_at_site(recording, lat_deg, lon_deg, alt_km, date, model, allow_extrapolation, notes,
                                      warnings_)
    declination, dec_unc, inclination = _site_angles(geo, warnings_)

    # ---- field strength: the model's total field when the calibration is in physical units
    units = calibration.units
    expected, expected_source = _expected_field(calibration, geo, model, field_tolerance_pct, warnings_)
    magnitude = np.linalg.norm(field_body, axis=1)
    field_ratio = magnitude / expected if expected > 0 else np.full(n, np.nan)
    if n:   # the unit check first: it names the unit that fits (the one apply makes)
        require_readings_unit(calibration, field_body, recording.units)
        calibration.check_magnitude(field_body, expected, f" ({expected_source})")
        scatter = calibration.scatter_warning(field_body)   # the check apply makes too
        if scatter:
            warnings_.append(scatter)

    # ---- dip
    applied = -down_from_pitch_roll(res.pitch_deg, res.roll_deg) if tilt in ("mean", "attitude") else None
    dip_error, reference_dip, reference_dip_source = _dip_error(recording, field_body, inclination, model, notes,
                                                                applied)

    with np.errstate(invalid="ignore"):
        disturbed = (np.abs(field_ratio - 1.0) > field_tolerance_pct / 100.0) | (np.abs(dip_error) > dip_tolerance_deg)
        disturbed |= ~np.isfinite(field_ratio)

    # ---- true heading and its uncertainty
    heading_true, true_unc, cal_err_summary, unc_summary = _true_heading(res, calibration, declination, dec_unc,
                                                                         notes)
    if tilt_cost is not None and math.isfinite(tilt_cost):
        true_unc = None if true_unc is None else np.hypot(true_unc, tilt_cost)
        unc_summary = None if unc_summary is None else float(math.hypot(unc_summary, tilt_cost))

    if check:
        # --tilt level: the accelerometer tilts no heading, so its sign is warned about, not refused
        warnings_.extend(check_conventions(recording, calibration, expected_inclination_deg=inclination,
                                            field_body=field_body, accel_tilts=tilt in ("accel", "mean")))
        # a recorded sign compares option strings only: readings of another logger that store gravity, not
        # specific force, are mirrored in the data, which only the dip shows (reviewer rev6), so it is judged too
        if inclination is None:
            warnings_.extend(against_calibration_dip(recording, calibration, dip_error, reference_dip,
                                                      tilt in ("accel", "mean")))

    return HeadingTable(
        heading_mag_deg=res.heading_deg, pitch_deg=res.pitch_deg, roll_deg=res.roll_deg, field_ratio=field_ratio,
        dip_error_deg=dip_error, disturbed=np.asarray(disturbed), unreliable=np.asarray(res.unreliable),
        t_s=recording.t_s, heading_true_deg=heading_true, heading_true_uncertainty_deg=true_unc,
        declination_deg=declination, declination_uncertainty_deg=dec_unc, inclination_deg=inclination,
        expected_field=expected, expected_field_source=expected_source, field_units=units,
        reference_dip_deg=reference_dip, reference_dip_source=reference_dip_source, level_assumed=level_assumed,
        tilt=tilt, tilt_heading_error_deg=tilt_cost,
        calibration_heading_error_deg=cal_err_summary, heading_true_uncertainty_summary_deg=unc_summary,
        model=model if geo is not None else None, notes=tuple(notes), warnings=tuple(dict.fromkeys(warnings_)),
        thresholds={"field_tolerance_pct": field_tolerance_pct, "dip_tolerance_deg": dip_tolerance_deg,
                    "accel_tolerance_pct": accel_tolerance_pct, "gimbal_limit_deg": gimbal_limit_deg})


__all__ = ["HeadingTable", "compute_heading", "calibration_warnings", "TILT_SOURCES"]
