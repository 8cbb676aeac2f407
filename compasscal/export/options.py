"""What an export is asked for: the formats, their instance numbering, the options, and the checks of those that
need no calibration fitting (units, instance range)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..data.calibration import Calibration
from ..core.errors import ExportError
from ..core.limits import EARTH_FIELD_UT, MAX_HEADING_ERROR_DEG
from ..core.units import normalise_unit, physical_unit_ut, unit_to_ut
from ..geometry.ellipsoid import raw_field_radius
from .rotation import ROTATION_MODES

EXPORT_FORMATS = ("ardupilot", "px4", "c", "json", "matlab")

#: --instance numbering per format: (first, last, what the numbers name). ArduPilot numbers its compasses from 1
#: (AP_Compass.cpp var_info: COMPASS_OFS, COMPASS_OFS2, COMPASS_OFS3), PX4 its calibration slots from 0
#: (CAL_MAG0..CAL_MAG3, Magnetometer.hpp MAX_SENSOR_COUNT 4); c, json and matlab hold one calibration and take none.
#: Log readers number a log's compasses from 0 (``instance`` in a calibration's provenance), ArduPilot's by priority:
#: log instance 1 is ArduPilot compass 2 unless COMPASS_PRIOn_ID reorder them (``parameter_slot``, export.compass).
INSTANCE_NUMBERING: dict[str, tuple[int, int, str]] = {
    "ardupilot": (1, 3, "1-based compass number: 1 = COMPASS_OFS_*, 2 = COMPASS_OFS2_*, 3 = COMPASS_OFS3_*"),
    "px4": (0, 3, "0-based calibration slot: 0 = CAL_MAG0_*, 1 = CAL_MAG1_*, ... 3 = CAL_MAG3_*"),
}

#: plausible magnetometer scales (LSB per gauss). Real parts span ~33 (AK8975, 0.3 uT/LSB) to ~16384 (MMC5983MA,
#: 18 bit) and ~15000 (RM3100 at cycle count 400); a decade of margin either side. Outside it the number is almost
#: certainly in another unit (gauss per LSB, LSB per uT or per mGauss) or a typo.
COUNTS_PER_GAUSS_RANGE = (10.0, 100000.0)

#: Earth's field strength anywhere on the surface, gauss (``limits.EARTH_FIELD_UT``; 1 gauss = 100 uT)
EARTH_FIELD_GAUSS = (EARTH_FIELD_UT[0] / 100.0, EARTH_FIELD_UT[1] / 100.0)


@dataclass(frozen=True)
class ExportOptions:
    """How an autopilot export treats what the firmware cannot express (see ``compasscal.export``)."""

    rotation: str = "auto"                  # "auto" (enum where it is within the limit as written, else custom where
    #                                       the log's firmware takes it and a slot is free), "enum"
    #                                       (nearest COMPASS_ORIENT / CAL_MAGn_ROT entry) or "custom" (the exact angles)
    max_heading_error_deg: float = MAX_HEADING_ERROR_DEG  # refuse when the calibration's predicted error with what
    #                                       the file drops is more, whether or not it drops anything
    #                                       (form.judge_written; the one heading limit, as calibrate/flight)
    allow_rotation_loss: bool = False       # write a drop anyway, stating its cost (not the calibration's own error)
    allow_radius_out_of_range: bool = False  # PX4: write a raw radius its calibrator rejects, saying so
    offsets_max_mgauss: float | None = None  # ArduPilot COMPASS_OFFS_MAX (500..3000; default 1800)
    sysid: int = 1                          # QGroundControl .params vehicle id (MAV_SYS_ID)
    compid: int = 1                         # ... and component id
    custom_slot: int = 1                    # ArduPilot CUST_ROTn slot for --rotation custom (1 or 2)
    mag_delay: bool = True                  # PX4: write the measured lag as EKF2_MAG_DELAY (one per vehicle)
    #: ArduPilot's custom form, set by ``firmware_input.resolve_rotation`` from the log ("" before): "cust_rot"
    #: (CUST_ROTn_*, COMPASS_ORIENTn = 100 + n) or "compass_cus" (the older COMPASS_CUS_*, COMPASS_ORIENTn = 100)
    custom_kind: str = ""
    #: ArduPilot, several compasses in one file: the one COMPASS_MOTCT a compass writing zero COMPASS_MOTn takes (the
    #: signal of another compass's term; ``writer.export_calibrations``), None: its own
    shared_motct: int | None = None
    #: ... and the compasses of that file writing their COMPASS_MOTn (PX4: CAL_MAGn_*COMP; a compass whose fit keeps
    #: the onboard term writes none, so its term stays on the vehicle); None: every compass of the file
    motor_written: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.rotation not in ROTATION_MODES:
            raise ExportError(f"unknown --rotation {self.rotation!r}; use one of {', '.join(ROTATION_MODES)}")
        if not (math.isfinite(self.max_heading_error_deg) and self.max_heading_error_deg > 0):
            raise ExportError(f"--max-heading-error must be a positive number of degrees, not "
                              f"{self.max_heading_error_deg}")
        if self.offsets_max_mgauss is not None and not 500 <= self.offsets_max_mgauss <= 3000:
            raise ExportError(f"--offsets-max {self.offsets_max_mgauss:g} is outside ArduPilot's COMPASS_OFFS_MAX "
                              "range 500..3000 mGauss; give the value set on the vehicle")
        if self.custom_kind not in ("", "cust_rot", "compass_cus", "px4"):
            raise ExportError(f"unknown custom rotation form {self.custom_kind!r}; use cust_rot, compass_cus or px4, "
                              "or leave it unset (export sets it from the log's parameters)")
        if self.custom_slot not in (1, 2):
            raise ExportError(f"ArduPilot has custom rotation slots 1 and 2 (CUST_ROT1_*, CUST_ROT2_*), not "
                              f"{self.custom_slot}")
        for name, value in (("--sysid", self.sysid), ("--compid", self.compid)):
            if not 1 <= value <= 255:
                raise ExportError(f"{name} must be a MAVLink id 1..255 (the vehicle's MAV_SYS_ID / component), "
                                  f"not {value}")


def check_counts_per_gauss(cal: Calibration, counts_per_gauss: float | None) -> None:
    """Refuse a --counts-per-gauss that cannot be right: not positive, implausible, or for a physical-unit file."""
    if counts_per_gauss is None:
        return
    if unit_to_ut(cal.units) is not None:
        raise ExportError(f"--counts-per-gauss applies only to a calibration in raw counts; this one is already in "
                          f"{cal.units} (drop the option)")
    if not (counts_per_gauss > 0 and math.isfinite(counts_per_gauss)):
        raise ExportError(f"--counts-per-gauss must be a positive number, got {counts_per_gauss}")
    lo, hi = COUNTS_PER_GAUSS_RANGE
    if not lo <= counts_per_gauss <= hi:
        raise ExportError(f"--counts-per-gauss {counts_per_gauss:g} is outside {lo:g}..{hi:g} LSB per gauss, the "
                          "range of real magnetometers (e.g. HMC5883L 1090, QMC5883L 3000/12000, LIS3MDL 6842 at "
                          "4 gauss); give the data sheet's LSB per gauss (not gauss per LSB, nor LSB per uT)")
    # the field the calibration saw, in gauss: Earth's is 0.15-1.0 gauss wherever a compass is used
    seen_gauss = raw_field_radius(cal.matrix, cal.field_strength) / counts_per_gauss
    if not EARTH_FIELD_GAUSS[0] <= seen_gauss <= EARTH_FIELD_GAUSS[1]:
        raise ExportError(f"with --counts-per-gauss {counts_per_gauss:g} the field this calibration saw would be "
                          f"{seen_gauss:.3g} gauss, not Earth's {EARTH_FIELD_GAUSS[0]:g}-{EARTH_FIELD_GAUSS[1]:g}: "
                          "check the sensor's range setting and its data sheet")


def unit_factor(cal: Calibration, target_unit: str, counts_per_gauss: float | None) -> float:
    """Multiply values in the calibration's unit by this to get ``target_unit``."""
    target = normalise_unit(target_unit)
    check_counts_per_gauss(cal, counts_per_gauss)
    size = unit_to_ut(cal.units)
    if size is None:
        if counts_per_gauss is None:
            raise ExportError(f"the calibration is in raw counts; {target} needs the sensor's scale: pass "
                              "--counts-per-gauss (the magnetometer's LSB per gauss, from its data sheet)")
        size = physical_unit_ut("gauss") / counts_per_gauss  # one count in uT
    return size / physical_unit_ut(target)


def check_instance(fmt: str, instance: int | None) -> None:
    """Refuse an --instance the format has no use for or out of its range (one line naming the valid range)."""
    if instance is None:
        return
    if fmt not in INSTANCE_NUMBERING:
        ranges = "; ".join(f"{name} {lo}..{hi}" for name, (lo, hi, _) in INSTANCE_NUMBERING.items())
        raise ExportError(f"--instance has no meaning for --format {fmt} (one calibration per file"
                          f"{', name it with --prefix' if fmt == 'c' else ''}); it applies to {ranges}")
    lo, hi, what = INSTANCE_NUMBERING[fmt]
    if not lo <= instance <= hi:
        raise ExportError(f"--instance {instance} is out of range for --format {fmt}: valid {lo}..{hi} ({what})")


#: the resolution of a float32 parameter relative to the magnitude it acts with (the firmware computes in float32)
FLOAT32_RESOLUTION = float(np.finfo(np.float32).eps)


def below_resolution_as_zero(values: np.ndarray, scale: float) -> np.ndarray:
    """``values`` with every entry below a float32 parameter's resolution at ``scale`` (``FLOAT32_RESOLUTION`` x
    |scale|: the largest magnitude it is added to in the firmware's arithmetic, a matrix's largest entry, an offset's
    field strength) set to 0: below it an entry changes nothing the firmware computes, and written it is float noise
    (CAL_MAG0_ZODIAG 1.37e-24 from a composed residual, stop 39). The one rule of every parameter exporter
    (``form.autopilot_form``, which ArduPilot's and PX4's take their values from)."""
    values = np.asarray(values, dtype=np.float64)
    return np.where(np.abs(values) < FLOAT32_RESOLUTION * abs(float(scale)), 0.0, values)


def fmt_float(value: float) -> str:
    """A float written so float32 parsing reproduces it and float64 keeps 9 significant digits."""
    text = f"{float(value):.9g}"
    return "0" if text in ("-0", "0") else text


#: the parameters one vehicle has one of, which several compasses' sections of one file (``--instance all``) would
#: each write: ArduPilot's COMPASS_MOTCT, PX4's CAL_MAG_COMP_TYP
SHARED_PARAMETERS = ("COMPASS_MOTCT", "CAL_MAG_COMP_TYP")


def set_above(name: str, shown: str, shared_above: dict[str, str] | None) -> str | None:
    """The comment a section of a parameter file writes for ``name`` (its value as written, ``shown``) when an
    earlier section of the file set that shared parameter (``shared_above``: what the earlier ones set, which this
    adds to; None: a file of one compass); None: write the parameter."""
    if shared_above is None or name not in SHARED_PARAMETERS:
        return None
    if name not in shared_above:
        shared_above[name] = shown
        return None
    if shared_above[name] != shown:
        raise ExportError(f"internal: the compasses of one file set {name} to {shared_above[name]} and {shown}")
    return f"# {name} {shown}: set once above (one for every compass)"
