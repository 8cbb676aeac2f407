"""The calibration's numbers as a compact terminal table (the report shows the same numbers as a page)."""

from __future__ import annotations

import numpy as np

from ..data.calibration import Calibration, PredictedHeadingError
from ..geometry.orientations import classify_matrix
from ..data.provenance import vehicle_log
from ..pipeline.lag import lag_statement
from ..pipeline.prediction_parts import ALTERNATIVES, parts_text


def _fmt(value, digits: int = 4) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float) and not np.isfinite(value):
        return "inf"
    return f"{value:.{digits}g}"


def mounting_text(matrix) -> str:
    """The rotation W holds (magnetometer -> accelerometer/body axes) and the autopilot orientation nearest it."""
    info = classify_matrix(matrix)
    if info.reflection:
        return info.describe()
    return (f"{info.angle_deg:.2f} deg; nearest autopilot orientation {info.nearest.label} "
            f"(COMPASS_ORIENT / CAL_MAGn_ROT), {info.residual_deg:.2f} deg from it")


def prediction_part_rows(pred: PredictedHeadingError) -> list[tuple[str, str]]:
    """The summary's rows under the predicted heading error: the parts that add (in quadrature) to it at each
    attitude it is stated at, and apart the misfit measures that do not (``pipeline.prediction_parts``), each 1
    sigma; what is not predicted."""
    at, counted, others = parts_text(pred)
    rows = []
    if counted or pred.unpredicted:
        text = [f"at {at}, adding in quadrature: {counted}"] if counted else []
        if pred.unpredicted:
            text.append("not predicted: " + "; ".join(pred.unpredicted))
        rows.append(("  of which", "; ".join(text)))
    if others:
        rows.append(("  alternatives", f"{others}, not added ({ALTERNATIVES})"))
    return rows


def assumed_dip_text(dip) -> str:
    """The dip not measured: the predicted figure stated at the span's upper end, and what it would be across it."""
    (lo, mid, hi), level, tilt = dip["dips_deg"], dip["level"], dip["tilt30"]
    return (f"not measured ({dip['term']}): the predicted figure is stated and judged at {hi:g} deg, the upper end of "
            f"the {lo:g}-{hi:g} deg assumed here (the dip that makes it worst); at {lo:g} / {mid:g} / {hi:g} deg it "
            f"would be {_fmt(level[0], 2)} / {_fmt(level[1], 2)} / {_fmt(level[2], 2)} deg level, {_fmt(tilt[0], 2)} / "
            f"{_fmt(tilt[1], 2)} / {_fmt(tilt[2], 2)} deg at 30 deg tilt (a site beyond the span costs more); to "
            f"measure it: {dip['how_to_measure']}")


def format_calibration(cal: Calibration) -> str:
    """Offset, matrix (with 1-sigma uncertainties), field strength and every quality figure and warning."""
    q = cal.quality
    o_std = cal.offset_std
    W_std = cal.matrix_std
    samples = "?" if q.n_samples is None else q.n_samples
    lines = [f"model {cal.model}  (frame: {cal.frame}, units: {cal.units}, samples: {samples})"]
    lines.append("offset o (calibrated = W @ (raw - o)):")
    for i, axis in enumerate("xyz"):
        pm = f" +- {_fmt(float(o_std[i]), 2)}" if o_std is not None else ""
        lines.append(f"  {axis}: {cal.offset[i]: .6g}{pm}")
    lines.append("matrix W:")
    for i in range(3):
        row = "  ".join(f"{cal.matrix[i, j]: .6f}" for j in range(3))
        pm = ("   +- " + " ".join(f"{W_std[i, j]:.1e}" for j in range(3))) if W_std is not None else ""
        lines.append(f"  [{row}]{pm}")
    lines.append(f"field strength: {_fmt(cal.field_strength, 6)} {cal.units}")
    pred = q.prediction
    rows = [
        ("field-strength scatter", f"{_fmt(q.field_scatter_pct, 3)} % of F"),
        ("sphere coverage (field)", f"{_fmt(q.field_coverage_pct, 3)} % of cells"),
        ("attitude coverage", "n/a" if q.attitude_coverage_pct is None
         else f"{_fmt(q.attitude_coverage_pct, 3)} % of cells"),
        ("predicted heading error", f"{_fmt(pred.level, 2)} deg level, {_fmt(pred.tilt30, 2)} deg "
                                    "at 30 deg tilt (1 sigma, worst over yaw)"
         + ("" if (pred.assumed or {}).get("tilt30_with_assumed") is None else
            f"; with the assumed terms {_fmt((pred.assumed or {})['level_with_assumed'], 2)} deg level, "
            f"{_fmt((pred.assumed or {})['tilt30_with_assumed'], 2)} deg at 30 deg tilt")),
        ("matrix condition", f"{_fmt(q.condition_number, 4)}, determinant {_fmt(q.determinant, 4)}"),
        ("noise (radial residual)", f"{_fmt(q.noise_std, 3)} {cal.units}"),
    ]
    parts = prediction_part_rows(pred)
    at = next(i for i, r in enumerate(rows) if r[0] == "predicted heading error") + 1
    assumed = pred.assumed or {}
    if assumed.get("level") is not None and "terms" in assumed:  # a vehicle method's assumed terms, one by one
        rows.insert(at, ("  assumed, not predicted", f"up to {_fmt(assumed['level'], 2)} deg level "
                                                     f"({_fmt(assumed.get('level_with_assumed'), 2)} deg with it): "
                         + "; ".join(f"{t['term']} ({_fmt(t.get('level'), 2)} deg)" for t in assumed["terms"])))
    elif assumed.get("level") is not None:  # stated apart: assumed, not predicted, not limited
        rows.insert(at, ("  assumed, not predicted", f"{assumed['term']}: {assumed['misalignment_prior_deg']:g} deg per "
                                                     f"axis would add up to {_fmt(assumed['level'], 2)} deg level "
                                                     f"({_fmt(assumed.get('level_with_assumed'), 2)} deg with it); "
                                                     f"to measure it: {assumed['how_to_measure']}"))
    dip = pred.assumed_dip
    if dip and "level" in dip:  # the dip the recording does not measure: the figures over its span, apart
        rows.insert(at, ("  assumed dip", assumed_dip_text(dip)))
    elif pred.dip_source == "given" and pred.dip_deg is not None:   # the site's dip from the user: stated at it
        # the file keeps |--dip-deg| only (the sign was judged against the measured dip's, where one was measured)
        rows.insert(at, ("  dip", f"{pred.dip_deg:g} deg given (|--dip-deg|: its sign, the hemisphere, does not "
                                  "change the heading error), not measured: the predicted figure is stated and "
                                  "judged at it"))
    elif dip:  # files before the whole prediction was stated over the span: its parameter part
        (lo, hi), (a, b) = dip["span_deg"], dip["level_from_parameters"]
        rows.insert(at, ("  assumed dip", f"{dip['dip_deg']:g} deg, not measured ({dip['term']}): at {lo:g}-{hi:g} "
                                          f"deg the parameter part would be {_fmt(a, 2)}-{_fmt(b, 2)} deg level; "
                                          f"to measure it: {dip['how_to_measure']}"))
    rows[at:at] = parts   # right below the figure it splits
    if q.mag_lag_measured_s is not None:  # the statement the notes make (pipeline.lag), its cost in "of which"
        rows.append(("magnetometer timing", lag_statement(q.mag_lag_measured_s, q.mag_lag_std_s,
                                                          q.mag_lag_s is not None,
                                                          vehicle_log=vehicle_log(cal.metadata))))
    check = q.identity_check
    if check:
        rows.append(("held-back field scatter", f"{check['scatter_fit_pct']:.3g} % fitted vs "
                                                f"{check['scatter_identity_pct']:.3g} % as logged"
                                                + (": input returned unchanged" if check["keep_input"] else "")))
    if q.covariance_inflation is not None and q.covariance_inflation > 1.0:
        rows.append(("residual correlation", f"lag-1 {q.residual_lag1_autocorrelation or 0.0:.2f}: uncertainties "
                                             f"widened x{q.covariance_inflation ** 0.5:.2f} (fewer independent "
                                             "samples than recorded)"))
    if q.small_sample_factor is not None and q.small_sample_factor >= 1.005:   # shown as x1.01 and more
        rows.append(("few samples", f"the noise is estimated on {q.residual_dof} residual degrees of freedom: "
                                    f"uncertainties widened x{q.small_sample_factor:.2f} (Student-t, 1 sigma)"))
    axes = (cal.metadata or {}).get("input_axes") or {}
    if axes and (axes.get("mag"), axes.get("accel")) != ("frd", "frd"):
        rows.append(("input axes", f"magnetometer {axes.get('mag')}, accelerometer {axes.get('accel')} "
                                   "(mapped to body FRD; --axes / --accel-axes)"))
    if cal.frame == "accelerometer":
        rows.append(("mounting rotation", mounting_text(cal.matrix)))
    if q.dip_deg is not None:
        rows.append(("dip angle", f"{_fmt(q.dip_deg, 4)} deg"))
    if q.missing_attitudes:
        rows.append(("missing attitudes", ", ".join(q.missing_attitudes)))
    elif q.missing_field_directions:
        rows.append(("missing field directions", ", ".join(q.missing_field_directions)))
    if q.dropped:
        rows.append(("dropped samples", ", ".join(f"{v} {k}" for k, v in q.dropped.items())))
    width = max(len(k) for k, _ in rows)
    lines += [f"{k:<{width}}  {v}" for k, v in rows]
    lines += [f"warning: {w}" for w in cal.warnings]
    return "\n".join(lines)
