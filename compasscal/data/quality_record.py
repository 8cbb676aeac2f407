"""The figures a calibration carries (``Calibration.quality``), typed and documented.

The file keeps its keys: ``CalibrationQuality.from_dict`` reads the ``quality`` object of a ``compasscal/1`` file
(every key optional; keys this version does not know are kept in ``extra`` and written back unchanged), and
``to_dict`` writes it with the keys it was given: a figure stated as None (null in the file, None in the producer's
dict, e.g. ``attitude_coverage_pct`` without an accelerometer) is written as null, as ``compasscal/1`` files always
had it; a figure never stated is left out (except the predicted heading error's ``level`` and ``tilt30``, which every
calibration states, as null when unknown).

Adding a figure is one line in the class that holds it, with its type, default None and a ``#:`` comment saying
what it is and its unit, e.g.::

    #: the magnetometer's lag behind the attitude that was compensated (s)
    mag_lag_s: float | None = None

The producer (pipeline, vehicle, flight) keeps writing the key into the dict it builds; reading and writing follow
from the annotation (float, int, bool, str, tuple[str, ...], a 3-vector, a mapping, a list of mappings or a nested
record). Code reads attributes (``cal.quality.field_scatter_pct``); ``get`` / ``[]`` / ``in`` give the same values
by the file's key, for users' code written against the JSON document (``in``: the figure has a value). The package
itself never reads a record by key (the tests fail when it does: ``tests/_support/quality_keys.py``), so that a
renamed or mistyped figure is an error mypy and the reader see.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar, Union

import numpy as np
import numpy.typing as npt

from ..core.errors import CalibrationFileError

FloatArray = npt.NDArray[np.float64]
_R = TypeVar("_R", bound="_Record")


class _Record:
    """Typed figures read from / written to a JSON object; unknown keys are kept in ``extra``."""

    #: fields written as null when None (every other None field is written only when it was stated as None)
    _ALWAYS: ClassVar[tuple[str, ...]] = ()
    extra: Mapping[str, Any]
    #: the figures stated as None (null) where the record was read: written back as null, so the file keeps its keys
    _stated_none: frozenset[str]

    @classmethod
    def from_dict(cls: type[_R], data: Mapping[str, Any] | _R | None, source: str = "calibration",
                  where: str = "quality") -> _R:
        """The record from a JSON object (or a dict built in code: numpy scalars and arrays are accepted)."""
        if isinstance(data, cls):
            return data
        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            raise CalibrationFileError(f"{source}: {where} must be an object of figures")
        kinds = _kinds(cls)
        values: dict[str, Any] = {}
        for key, value in data.items():
            if key in kinds and key != "extra":
                values[key] = _convert(kinds[key], value, f"{source}: {where}.{key}")
        extra = {str(k): v for k, v in data.items() if k not in kinds or k == "extra"}
        stated_none = frozenset(k for k, v in values.items() if v is None)
        return cls(**values, extra=extra, _stated_none=stated_none)  # type: ignore[call-arg]

    def to_dict(self) -> dict[str, Any]:
        """The JSON object (plain Python values; non-finite numbers become null)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            if f.name in _NOT_FIGURES:
                continue
            value = getattr(self, f.name)
            if value is None and f.name not in self._ALWAYS and f.name not in self._stated_none:
                continue
            out[f.name] = jsonable(value)
        out.update(jsonable(dict(self.extra)))
        return out

    # the file's keys, for code written against the JSON document
    def get(self, key: str, default: Any = None) -> Any:
        value = self._lookup(key)
        return default if value is None else value

    def __getitem__(self, key: str) -> Any:
        if key not in self.extra and (key == "extra" or key not in _kinds(type(self))):
            raise KeyError(key)
        return self._lookup(key)

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str) and self._lookup(key) is not None

    def _lookup(self, key: str) -> Any:
        if key != "extra" and key in _kinds(type(self)):
            return getattr(self, key)
        return self.extra.get(key)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Record) and type(other) is type(self) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]


#: the measures of what a calibration leaves in the field, of which only the largest enters the prediction, once
#: (``pipeline.prediction.measured_misfit_deg``, ``largest_misfit_measure``); per attitude also
#: ``{key}_from_unresolved_iron``
MISFIT_MEASURES = ("from_model_misfit", "from_input_misfit", "from_residual_structure")
#: the misfit measures in words, as every page, the refusal and the verdict name them (``pipeline.prediction_parts``,
#: ``quality.verdict``): here, below both, so that they say it the same way
MISFIT_LABELS = {"from_model_misfit": "model misfit", "from_input_misfit": "the input's own misfit",
                 "from_residual_structure": "residual structure", "level_from_unresolved_iron": "unresolved iron",
                 "tilt30_from_unresolved_iron": "unresolved iron"}


def finite_or_none(value: Any) -> float | None:
    """A number as a plain float, or None when it is missing, not a number, or not finite (JSON's null)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def misfit_measures(pred: Mapping[str, Any] | _Record, key: str | None = None) -> dict[str, float]:
    """The misfit measures a prediction (its dict or ``PredictedHeadingError``) carries at ``key`` (level / tilt30;
    None: both), by name: the largest of them is the one that enters (``largest_misfit_measure``); the pages print
    the others apart, as alternatives. One rule for the pipeline's figure and the verdict's sentence."""
    iron = ("level", "tilt30") if key is None else (key,)
    names = (*MISFIT_MEASURES, *(f"{k}_from_unresolved_iron" for k in iron))
    # a record's fields by attribute, the per-attitude iron (no field: kept in ``extra``) from extra
    values = {name: finite_or_none(pred.get(name) if not isinstance(pred, _Record) else
                                   getattr(pred, name) if name in _kinds(type(pred)) else pred.extra.get(name))
              for name in names}
    return {name: value for name, value in values.items() if value is not None}


def largest_misfit_measure(pred: Mapping[str, Any] | _Record, key: str | None = None) -> str | None:
    """The name of the misfit measure that enters the prediction at ``key`` (None where it carries none)."""
    measures = misfit_measures(pred, key)
    return max(measures, key=measures.__getitem__, default=None)


@dataclass(frozen=True, eq=False)
class PredictedHeadingError(_Record):
    """The worst 1-sigma heading error over 360 deg of yaw that the calibration predicts (deg), and its parts."""

    _ALWAYS: ClassVar[tuple[str, ...]] = ("level", "tilt30")

    #: level, all predicted parts combined (RSS); None when the model gives no covariance
    level: float | None = None
    #: at 30 deg tilt, all parts combined
    tilt30: float | None = None
    #: the dip the figures are stated at (deg, positive down): the measured one, else the assumed span's upper end
    #: (pipeline.assumed_dip.stated_dip)
    dip_deg: float | None = None
    #: whether the recording measured that dip (False: assumed; the figures over the span are in ``assumed_dip``)
    dip_measured: bool | None = None
    #: where that dip comes from: "measured" (the recording), "given" (the user's --dip-deg) or "assumed"
    dip_source: str | None = None
    #: (files before the split into dip_deg / dip_measured, and the vehicle and flight workflows' predictions) the
    #: dip the prediction was stated at, measured where it could be despite the name
    dip_deg_assumed: float | None = None
    #: the part from the parameter covariance alone (what the refusal threshold judges)
    level_from_parameters: float | None = None
    tilt30_from_parameters: float | None = None
    #: (files before the prediction/assumption split) the unknown magnetometer-to-body rotation's part
    level_from_unknown_rotation: float | None = None
    tilt30_from_unknown_rotation: float | None = None
    #: the prior per axis of that rotation (deg); None for an accelerometer-frame fit
    misalignment_prior_deg: float | None = None
    #: the part a simpler model's misfit costs, against the richer reference model named
    from_model_misfit: float | None = None
    misfit_reference_model: str | None = None
    #: the part an uncompensated magnetometer lag costs (RMS)
    from_lag: float | None = None
    #: the part from the uncertainty of the gyro-measured magnetometer-to-body rotation (pipeline.kinematic)
    level_from_measured_rotation: float | None = None
    tilt30_from_measured_rotation: float | None = None
    #: the part a residual far beyond the sensor's noise costs (pipeline.consistency)
    from_residual_beyond_noise: float | None = None
    #: an identity calibration's own held-back misfit (the input as it stands)
    from_input_misfit: float | None = None
    #: the part the residual's structure costs: its 1-s window means beyond the noise, as heading at the site's
    #: dip (pipeline.prediction); only the largest of it, from_model_misfit and from_input_misfit enters
    from_residual_structure: float | None = None
    #: how it was measured: windows, the radial noise and structure (% of the field)
    residual_structure: Mapping[str, Any] | None = None
    #: the widening of the parameter part by the residuals' correlation in time (block sandwich), and the
    #: covariance inflation it amounts to at the worst attitude (the lag-1 figure included)
    level_from_correlation: float | None = None
    tilt30_from_correlation: float | None = None
    level_correlation_inflation: float | None = None
    tilt30_correlation_inflation: float | None = None
    #: the assumed, not predicted, term (mounting-rotation prior): its size, the total with it, how to measure it
    assumed: Mapping[str, Any] | None = None
    #: where the dip was assumed, not measured: the parameter part over a span of dips, how to measure it
    #: (pipeline.assumed_dip; stated apart, never counted)
    assumed_dip: Mapping[str, Any] | None = None
    #: what could not be predicted from these data, in words
    unpredicted: tuple[str, ...] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)
    _stated_none: frozenset[str] = field(default=frozenset(), repr=False)

    @property
    def worst(self) -> float | None:
        """The larger of ``level`` and ``tilt30`` (None when neither is known)."""
        known = [v for v in (self.level, self.tilt30) if v is not None and math.isfinite(v)]
        return max(known) if known else None


@dataclass(frozen=True, eq=False)
class CalibrationQuality(_Record):
    """What the data support, for one calibration. Every figure is optional: each workflow states its own
    (``calibrate``: the fit figures; ``vehicle``: the method's; ``flight``: the held-back residuals)."""

    # -------------------------------------------------------------- samples (calibrate)
    #: samples fitted / read (after and before dropping non-finite rows and thinning)
    n_samples: int | None = None
    n_input_samples: int | None = None
    #: quasi-static samples (gravity measurable)
    n_quasi_static: int | None = None
    #: rows read before thinning, when the recording was thinned
    n_rows_read: int | None = None
    #: samples dropped, by reason
    dropped: Mapping[str, int] | None = None
    #: the --model asked for ("auto" or a model name)
    model_requested: str | None = None
    # -------------------------------------------------------------- fit
    #: std of |calibrated| in % of the field strength
    field_scatter_pct: float | None = None
    #: radial residual noise (std, calibration's units) and RMS
    noise_std: float | None = None
    radial_rms: float | None = None
    #: lag-1 autocorrelation of the radial residual, and the covariance inflation it caused (>= 1)
    residual_lag1_autocorrelation: float | None = None
    covariance_inflation: float | None = None
    #: residual degrees of freedom the noise is estimated on, and the Student-t widening of the 1-sigma figures
    #: they cost (pipeline.samples; the covariance carries it squared)
    residual_dof: int | None = None
    small_sample_factor: float | None = None
    #: Bayesian information criterion of the radial residual
    bic: float | None = None
    #: condition number and determinant of W
    condition_number: float | None = None
    determinant: float | None = None
    determinant_sign: int | None = None
    symmetric_part_positive_definite: bool | None = None
    #: the field strength the fit sees, F / det(W)^(1/3), in the calibration's units and in uT
    fitted_radius: float | None = None
    fitted_radius_uT: float | None = None
    #: 1-sigma of offset (3) and matrix (3x3)
    parameter_std: Mapping[str, Any] | None = None
    #: the steady-field consistency check (pipeline.consistency)
    model_check: Mapping[str, Any] | None = None
    #: fitted dip (deg, positive down); the dip measured from gravity where no model fitted one
    dip_deg: float | None = None
    dip_deg_measured: float | None = None
    #: the site's dip the user gave (|--dip-deg|, deg): stated at where the recording measures none
    dip_given_deg: float | None = None
    predicted_heading_error_deg: PredictedHeadingError | None = None
    # -------------------------------------------------------------- coverage
    #: share of the sphere's cells the calibrated field / gravity visited (%)
    field_coverage_pct: float | None = None
    attitude_coverage_pct: float | None = None
    missing_field_directions: tuple[str, ...] | None = None
    missing_attitudes: tuple[str, ...] | None = None
    #: largest tilt the accelerometer saw (deg)
    max_tilt_deg: float | None = None
    # -------------------------------------------------------------- rotation, timing, choice
    #: an accelerometer-frame W's mounting (nearest orientation entry, residual rotation) and its angle (deg)
    mounting: Mapping[str, Any] | None = None
    rotation_deg: float | None = None
    #: whether the data support the magnetometer-to-body rotation (observability, hold-out, stability)
    rotation_check: Mapping[str, Any] | None = None
    #: auto's check that the input is not already calibrated (held-back scatter fitted vs as logged)
    identity_check: Mapping[str, Any] | None = None
    #: the magnetometer lag that was compensated (s; None when not), as measured, and its standard error
    mag_lag_s: float | None = None
    mag_lag_measured_s: float | None = None
    mag_lag_std_s: float | None = None
    #: the heading error the magnetometer lag costs where the firmware does not compensate it (deg, RMS)
    lag_heading_error_deg: float | None = None
    #: flight: that cost at the end of the lag's interval (estimate +- 2 jackknife standard errors), and whether
    #: the flight determines the lag (False: its interval includes 0 and is wide; PX4's export keeps EKF2_MAG_DELAY)
    lag_heading_error_interval_deg: float | None = None
    mag_lag_determined: bool | None = None
    #: the gyro-measured magnetometer-to-body rotation and whether it was applied (pipeline.kinematic)
    kinematic_rotation: Mapping[str, Any] | None = None
    #: every candidate model: its BIC, field scatter and the reason it was refused
    candidates: Mapping[str, Any] | None = None
    # -------------------------------------------------------------- vehicle (methods' own figures: method_* in extra)
    vehicle_method: str | None = None
    steps: tuple[str, ...] | None = None
    assumptions: tuple[str, ...] | None = None
    notes: tuple[str, ...] | None = None
    #: 1-sigma of the total offset; the sensor's own offset (bench) and the vehicle's hard iron (total - sensor)
    offset_std: FloatArray | None = None
    sensor_offset: FloatArray | None = None
    vehicle_hard_iron: FloatArray | None = None
    #: the comparison with the full rotation of the mounted compass (--reference), by method
    reference_check: Mapping[str, Any] | None = None
    #: every method tried: its offset or why it was refused
    methods: Mapping[str, Any] | None = None
    #: the refusal threshold the calibration was judged with (deg)
    max_heading_error_deg: float | None = None
    # -------------------------------------------------------------- flight
    #: held-back / in-sample residuals (mGauss, coverage-weighted; robust and plain)
    heldout_residual_mgauss: float | None = None
    heldout_residual_plain_mgauss: float | None = None
    residual_mgauss: float | None = None
    #: share of attitude cells the flight covered (0..1) and the spread of field directions (deg)
    attitude_coverage: float | None = None
    direction_spread_deg: float | None = None
    #: the lag fitted between magnetometer and attitude (s)
    lag_s: float | None = None
    #: samples the flight fit used
    samples: int | None = None
    #: every nested model scored on held-back blocks
    models: tuple[Mapping[str, Any], ...] | None = None
    #: 1-sigma of the interference coefficients (calibration's units per A or per unit throttle)
    interference_std: FloatArray | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)
    _stated_none: frozenset[str] = field(default=frozenset(), repr=False)

    @property
    def prediction(self) -> PredictedHeadingError:
        """The predicted heading error (an empty one when the calibration states none)."""
        return self.predicted_heading_error_deg or PredictedHeadingError()

    def replace(self, **changes: Any) -> "CalibrationQuality":
        """A copy with some figures changed (the record is frozen)."""
        return dataclasses.replace(self, **changes)


# ---------------------------------------------------------------------------------------------------- conversion
_KINDS: dict[type, dict[str, Any]] = {}


def _kinds(cls: type) -> dict[str, Any]:
    """Field name -> its type with None taken out (resolved once per class)."""
    if cls not in _KINDS:
        _KINDS[cls] = _resolve_kinds(cls)
    return _KINDS[cls]


#: fields of a record that are not figures of the file
_NOT_FIGURES = ("extra", "_stated_none")


def _resolve_kinds(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if f.name == "_stated_none":
            continue
        kind = hints[f.name]
        if typing.get_origin(kind) in (Union, types.UnionType):
            arms = [a for a in typing.get_args(kind) if a is not type(None)]
            kind = arms[0] if len(arms) == 1 else kind
        out[f.name] = kind
    return out


def _convert(kind: Any, value: Any, where: str) -> Any:
    if value is None:
        return None
    origin = typing.get_origin(kind)
    if isinstance(kind, type) and issubclass(kind, _Record):
        return kind.from_dict(value, where.split(": ", 1)[0], where.split(": ", 1)[-1])
    if kind is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise CalibrationFileError(f"{where} must be true or false, not {value!r}")
        return bool(value)
    if kind is int:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer, float, np.floating)) \
                or not float(value).is_integer():
            raise CalibrationFileError(f"{where} must be a whole number, not {value!r}")
        return int(value)
    if kind is float:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise CalibrationFileError(f"{where} must be a number, not {value!r}")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise CalibrationFileError(f"{where} must be text, not {value!r}")
        return str(value)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise CalibrationFileError(f"{where} must be a list, not {value!r}")
        item = typing.get_args(kind)[0]
        return tuple(_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value))
    if origin is Mapping or kind is Mapping:
        if not isinstance(value, Mapping):
            raise CalibrationFileError(f"{where} must be an object, not {value!r}")
        return dict(value)
    if origin is np.ndarray:
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise CalibrationFileError(f"{where} must be a list of numbers, not {value!r}") from None
        return array
    raise TypeError(f"{where}: no conversion for {kind!r}")  # a field declared with a type this module cannot read


def jsonable(value: Any) -> Any:
    """Numpy scalars/arrays and records -> plain Python; non-finite floats -> None (JSON has no NaN)."""
    if isinstance(value, _Record):
        return value.to_dict()
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


__all__ = ["CalibrationQuality", "PredictedHeadingError", "FloatArray", "MISFIT_MEASURES", "MISFIT_LABELS",
           "misfit_measures", "largest_misfit_measure", "finite_or_none", "jsonable"]
