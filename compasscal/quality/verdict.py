"""One rule for "good", stated the same way by calibrate's report, live and the flight / vehicle / heading pages.

A calibration is accepted when the pipeline accepts it: its whole predicted heading error (parameter uncertainty,
a measured rotation's uncertainty, the model misfit, a residual beyond the noise: ``pipeline.run``) is within
``--max-heading-error``. The part the magnetometer's lag costs where the firmware does not remove it is predicted
and stated, not judged (``figures.judged_heading_error_deg``). An assumed term (the magnetometer-to-body rotation a
magnetometer-only fit cannot see) is not predicted from the data: it is stated apart, with its size, and not
judged. A verdict names the limit, the figure it judged, and the parts that make up most of it with what would
remove them, instead of "Accepted ... 2 deg" under a 1 deg limit with the reason only in a warning.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..data.quality_record import MISFIT_LABELS, CalibrationQuality, largest_misfit_measure, misfit_measures
from .figures import judged_heading_error_deg


def _num(value) -> float | None:
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else None


#: the parts of a prediction (``PredictedHeadingError`` attributes, and the per-attitude iron) other than the
#: parameters', and their fix; of the misfit measures only the one that enters is named
_OTHER_PARTS = (
    ("level_from_measured_rotation", "the uncertainty of the gyro-measured magnetometer-to-body rotation",
     "record more rotation about every axis"),
    ("from_residual_beyond_noise", "the residual beyond the sensor's noise",
     "check for interference or a moving field during the recording"),
    ("from_model_misfit", "the model's misfit (residual structure the model cannot describe)",
     "check for interference or a moving field during the recording"),
    ("from_input_misfit", f"{MISFIT_LABELS['from_input_misfit']} (the input kept as it stands: no fit beat it on "
     "held-back samples)", "check for interference or a moving field, and record through more orientations"),
    ("from_residual_structure", "the residual's structure over 1-s windows (what the model leaves in the field)",
     "check for interference, a moving field or iron that moves with the sensor during the recording"),
    ("level_from_correlation", "the residuals' correlation in time (fewer independent samples than readings)",
     "record longer, through more orientations"),
    ("from_lag", "the magnetometer's lag behind the gyro, which no ArduPilot parameter removes (stated, not judged)",
     "compensate the lag (PX4: EKF2_MAG_DELAY, which the PX4 export writes from a vehicle log) or pair readings "
     "by time"),
    # the iron a simpler model leaves out, per attitude: a file key (the record's ``extra``), no attribute; named as
    # the pages and the refusal name it (``MISFIT_LABELS``)
    *((f"{key}_from_unresolved_iron",
       f"the {MISFIT_LABELS[f'{key}_from_unresolved_iron']} (what the iron the simpler model leaves out may cost: "
       "these samples do not determine the full model)",
       "turn the sensor through more orientations so that the full model is determined")
      for key in ("level", "tilt30")),
)
#: the misfit measures among the parts (``quality_record.misfit_measures``): only the counted one is named
_MEASURES = frozenset(MISFIT_LABELS)


@dataclass(frozen=True)
class HeadingVerdict:
    """What a page says about a calibration's predicted heading error and the limit it was judged against."""

    accepted: bool
    limit_deg: float | None
    judged_deg: float | None          # the figure the limit judged: the whole prediction (worst of level / 30 deg tilt)
    total_level_deg: float | None
    total_tilt30_deg: float | None
    beyond_limit: list[str] = field(default_factory=list)   # parts above half the limit, with their fix
    assumed: str | None = None        # the assumed (not predicted, not judged) term, in words
    lag_deg: float | None = None      # the lag part: predicted, not judged (figures.judged_heading_error_deg)

    @property
    def within_limit(self) -> bool:
        """The whole prediction, not only the judged part, is within the limit."""
        worst = max((v for v in (self.total_level_deg, self.total_tilt30_deg) if v is not None), default=None)
        return worst is not None and self.limit_deg is not None and worst <= self.limit_deg

    def sentence(self) -> str:
        """'predicted heading error 2.50 deg level, 3.10 deg at 30 deg tilt; judged against --max-heading-error
        1 deg on its parameter part 0.40 deg: within it; the total is larger because of ...'."""
        if self.total_level_deg is None and self.total_tilt30_deg is None:
            head = "predicted heading error unknown (this model gives no uncertainty)"
        else:
            tilt = "" if self.total_tilt30_deg is None else f", {_fmt(self.total_tilt30_deg)} deg at 30 deg tilt"
            head = f"predicted heading error {_fmt(self.total_level_deg)} deg level{tilt} (1 sigma, worst over yaw)"
        if self.limit_deg is None:
            return head
        if self.judged_deg is None:
            judged = f"no predicted error to judge against --max-heading-error {self.limit_deg:g} deg"
        else:
            word = "within" if self.judged_deg <= self.limit_deg else "above"
            judged = (f"judged against --max-heading-error {self.limit_deg:g} deg on the whole predicted figure "
                      f"{'less the lag part ' if self.lag_deg else ''}{_fmt(self.judged_deg)} deg: {word} it")
        out = f"{head}; {judged}"
        if self.beyond_limit:
            out += "; its largest parts: " + "; ".join(self.beyond_limit)
        if self.assumed:
            out += f"; not predicted, not judged: {self.assumed}"
        return out


def _fmt(value: float | None) -> str:
    """Two significant digits, as the pages print figures (``report.page.fmt(value, 2)``)."""
    return "n/a" if value is None else f"{value:.2g}"


def _record(quality: CalibrationQuality | Mapping[str, Any] | None) -> CalibrationQuality:
    """The typed record (a dict written against the JSON document, e.g. a file's ``quality``, is read as one)."""
    return CalibrationQuality.from_dict(quality)


def heading_verdict(quality: CalibrationQuality | Mapping[str, Any] | None, limit_deg: float | None,
                    accepted: bool = True) -> HeadingVerdict:
    """The verdict on a calibration's ``quality`` (its ``predicted_heading_error_deg``) under ``limit_deg``."""
    pred = _record(quality).prediction
    level, tilt30 = _num(pred.level), _num(pred.tilt30)
    # the whole prediction less the lag part (stated, not judged: figures.judged_heading_error_deg)
    judged = judged_heading_error_deg({"level": level, "tilt30": tilt30, "from_lag": _num(pred.from_lag)})
    assumed_part = pred.assumed or {}
    assumed = None
    if _num(assumed_part.get("level")) is not None:
        assumed = (f"{assumed_part.get('term', 'an assumed term')} could add {_fmt(_num(assumed_part.get('level')))} "
                   f"deg level; to measure it: {assumed_part.get('how_to_measure', 'see the report')}")
    beyond = []
    # only the largest misfit measure enters the figure (the page's "alternatives" row lists the others, not added)
    measures = misfit_measures(pred)
    counted = largest_misfit_measure(pred)
    if limit_deg is not None:
        for name, what, fix in _OTHER_PARTS:
            if name in _MEASURES and name != counted:
                continue
            value = measures[name] if name == counted else _num(getattr(pred, name))
            if value is not None and value > 0.5 * limit_deg:
                beyond.append(f"{what} ({_fmt(value)} deg): {fix}")
    return HeadingVerdict(accepted, limit_deg, judged, level, tilt30, beyond, assumed, _num(pred.from_lag))


def coverage_sentence(quality: CalibrationQuality | Mapping[str, Any] | None,
                      missing: list[str] | tuple[str, ...] = ()) -> str:
    """'sphere coverage 23 % of cells; 5 orientations never seen (...): more turning tightens the fit'."""
    cov = _num(_record(quality).field_coverage_pct)
    text = f"sphere coverage {cov:.0f} % of cells" if cov is not None else "sphere coverage unknown"
    if missing:
        shown = ", ".join(list(missing)[:3]) + (f" and {len(missing) - 3} more" if len(missing) > 3 else "")
        text += (f"; {len(missing)} orientation(s) never seen ({shown}): the prediction already counts what "
                 "they would add, and turning through them tightens it")
    return text


def short_reasons(reason: str, limit: int = 4) -> list[str]:
    """A long refusal reason ('a; b; c ...') as a short list of its clauses, each cut to one line."""
    parts = [p.strip() for p in str(reason).replace("\n", " ").split("; ") if p.strip()]
    out = [p if len(p) <= 200 else p[:197].rstrip() + "..." for p in parts[:limit]]
    if len(parts) > limit:
        out.append(f"and {len(parts) - limit} more (see the warnings)")
    return out


# ------------------------------------------------------------------------------------------ compasses compared
#: ArduPilot AP_Compass.h / Compass::consistent() (AP_Arming's "Compasses inconsistent" pre-arm failure): every
#: compass used for yaw against the primary, in body axes
ARDUPILOT_MAX_XYZ_ANGLE_DEG = 90.0       # AP_COMPASS_MAX_XYZ_ANG_DIFF radians(90)
ARDUPILOT_MAX_XY_ANGLE_DEG = 60.0        # AP_COMPASS_MAX_XY_ANG_DIFF radians(60)
ARDUPILOT_MAX_XY_LENGTH_MGAUSS = 200.0   # AP_COMPASS_MAX_XY_LENGTH_DIFF
#: PX4 commander MagnetometerChecks::consistencyCheck: sensor_preflight_mag mag_inconsistency_angle (the angle
#: between the primary's field and another's) > COM_ARM_MAG_ANG, default 60 deg
PX4_MAX_ANGLE_DEG = 60.0
#: beyond this the two compasses' headings differ enough that one of them is off by at least half of it: a
#: heading problem long before either firmware refuses to arm (compasscal's own threshold, not a firmware's)
HEADING_DISAGREEMENT_DEG = 5.0


@dataclass(frozen=True)
class CompassConsistency:
    """Two compasses' calibrated fields compared the way the firmware's pre-arm checks compare them."""

    angle_deg: float                       # median 3-D angle between the fields
    xy_angle_deg: float | None             # median angle between their horizontal (body x-y) parts
    xy_length_diff_mgauss: float | None    # median |xy_a - xy_b|
    failing_fraction: dict[str, float]     # per firmware: the share of samples its pre-arm check would fail

    @property
    def inconsistent(self) -> bool:
        """Either firmware's pre-arm check would fail on the typical (median) sample."""
        return any(f > 0.5 for f in self.failing_fraction.values())

    @property
    def disagree(self) -> bool:
        return (self.xy_angle_deg if self.xy_angle_deg is not None else self.angle_deg) > HEADING_DISAGREEMENT_DEG

    def sentence(self, names: str = "the compasses") -> str:
        """'compasses inconsistent (...): ...' / 'compasses disagree (...): ...' / 'compasses consistent (...): ...',
        with the firmware's limits."""
        xy = "" if self.xy_angle_deg is None else f", horizontal {self.xy_angle_deg:.1f} deg"
        length = "" if self.xy_length_diff_mgauss is None else \
            f", horizontal length difference {self.xy_length_diff_mgauss:.0f} mGauss"
        measured = f"median angle between their calibrated fields {self.angle_deg:.1f} deg{xy}{length}"
        limits = (f"ArduPilot's pre-arm limits {ARDUPILOT_MAX_XYZ_ANGLE_DEG:g} deg (3-D) / "
                  f"{ARDUPILOT_MAX_XY_ANGLE_DEG:g} deg (horizontal) / {ARDUPILOT_MAX_XY_LENGTH_MGAUSS:g} mGauss, "
                  f"PX4's COM_ARM_MAG_ANG {PX4_MAX_ANGLE_DEG:g} deg")
        fails = ", ".join(f"{k}'s on {100 * v:.1f} % of the samples" for k, v in self.failing_fraction.items() if v > 0)
        if self.inconsistent:
            return (f"compasses inconsistent ({names}): {measured}; the pre-arm check would fail ({fails}; "
                    f"{limits}): recalibrate or check each compass's orientation")
        head = "compasses disagree" if self.disagree else "compasses consistent"
        tail = (f"; within {limits}{' (failing ' + fails + ')' if fails else ''}, but above the "
                f"{HEADING_DISAGREEMENT_DEG:g} deg at which one compass's heading is off by at least half of it"
                if self.disagree else f"; within {limits}")
        return f"{head} ({names}): {measured}{tail}"


def _angles(a, b):
    import numpy as np

    def angle(x, y):
        c = np.sum(x * y, 1) / (np.linalg.norm(x, axis=1) * np.linalg.norm(y, axis=1))
        return np.degrees(np.arccos(np.clip(c, -1, 1)))

    return angle(a, b), angle(a[:, :2], b[:, :2]), np.linalg.norm(a[:, :2] - b[:, :2], axis=1)


def compass_consistency(field_a_mgauss, field_b_mgauss) -> CompassConsistency:
    """Compare two compasses' calibrated body-frame fields (N, 3) in mGauss sample by sample, with each firmware's
    pre-arm check (ArduPilot ``Compass::consistent``, PX4 ``MagnetometerChecks::consistencyCheck``)."""
    import numpy as np

    a, b = np.asarray(field_a_mgauss, dtype=float), np.asarray(field_b_mgauss, dtype=float)
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    xyz, xy, length = _angles(a[ok], b[ok])
    ardupilot = (xyz > ARDUPILOT_MAX_XYZ_ANGLE_DEG) | (xy > ARDUPILOT_MAX_XY_ANGLE_DEG) | \
        (length > ARDUPILOT_MAX_XY_LENGTH_MGAUSS)
    px4 = xyz > PX4_MAX_ANGLE_DEG
    return CompassConsistency(float(np.median(xyz)), float(np.median(xy)), float(np.median(length)),
                              {"ArduPilot": float(np.mean(ardupilot)), "PX4": float(np.mean(px4))})


def consistency_from_angle(angle_deg: float) -> CompassConsistency:
    """The same verdict when only the median 3-D angle is known (a fleet's table): the horizontal checks are
    left out, the 3-D ones applied to the median."""
    return CompassConsistency(float(angle_deg), None, None,
                              {"ArduPilot": float(angle_deg > ARDUPILOT_MAX_XYZ_ANGLE_DEG),
                               "PX4": float(angle_deg > PX4_MAX_ANGLE_DEG)})
