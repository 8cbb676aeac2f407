"""Why the calibration run refuses, in words that say what to do (``pipeline.run``): no model supported by the data,
and a predicted heading error beyond --max-heading-error."""

from __future__ import annotations

from ..core.errors import FitRefused
from ..data import preprocess
from ..data.recording import Recording
from ..quality import figures as quality
from . import samples
from .judge import MORE_DATA, Verdict
from .prediction_parts import parts_text

#: below this field coverage a refusal also names the turn-only procedure (a vehicle turned level covers a band)
TURN_ONLY_HINT_COVERAGE = 0.3


def turn_only_hint(recording: Recording) -> str:
    source = recording.source or "RECORDING.csv"
    if _flight_log(recording):   # its attitude and GPS calibrate in flight
        return (f"for a flight log, calibrate in flight: 'compasscal flight {source} -o cal.json' (the logged "
                "attitude and the field model at the logged position stand in for the orientations a hand-held "
                "recording turns through)")
    return (f"for a vehicle that cannot be tipped over, calibrate the level turn with 'compasscal vehicle --method "
            f"turn-only --turn {source} --lat DEG --lon DEG --date YYYY-MM-DD -o cal.json' (the vertical field "
            "from the field model; or --gain COUNTS_PER_UT instead of the site)")


def _flight_hint(recording: Recording | None) -> str:
    """'; for a flight log, calibrate in flight: ...' for every refusal of a flight log, whatever its coverage
    (referee L3: an identity refused at 18.4 deg named only more rotation), else ''."""
    return f"; {turn_only_hint(recording)}" if recording is not None and _flight_log(recording) else ""


def _flight_log(recording: Recording) -> bool:
    return bool(recording.metadata.get("autopilot"))   # a flight log (ArduPilot, PX4): its kind, not its coverage


def no_model(model: str, order: list[str], verdicts: dict[str, Verdict], cov: quality.Coverage,
             recording: Recording | None = None) -> FitRefused:
    missing = samples.named_missing(cov)
    hint = f" (missing: {', '.join(missing)})" if missing else ""
    first = order[0]
    if model != "auto" and first in verdicts:
        return FitRefused(f"model {model}: {verdicts[first].problems[0]}{hint}{_flight_hint(recording)}")
    by_reason: dict[str, list[str]] = {}
    for n, v in verdicts.items():
        if v.problems:
            by_reason.setdefault(v.problems[0], []).append(n)
    reasons = "; ".join(f"{', '.join(names)}: {reason}" for reason, names in by_reason.items())
    turn = _flight_hint(recording)
    if recording is not None and not turn and cov.field_fraction < TURN_ONLY_HINT_COVERAGE:
        turn = f"; {turn_only_hint(recording)}"
    return FitRefused(f"no model is supported by the data ({reasons or 'too few samples'}){hint}{turn}")


class IdentityRefused(FitRefused):
    """The input kept as it stands refused on its own prediction: final (``pipeline.run``): every model lost to it on
    held-back samples, so no other is tried (each would re-run the identity check and keep the input again)."""


def check_stated(pred: dict, max_heading_error_deg: float, name: str) -> None:
    """--max-heading-error applies to the whole predicted heading error, not only its parameter part (issue 22),
    less the part the magnetometer's lag costs (``quality.judged_heading_error_deg``: no calibration removes it).
    The parts named are those that add (in quadrature) to the figure judged, at the attitude it is the worst at (the
    other misfit measures apart: ``prediction_parts``)."""
    stated = quality.judged_heading_error_deg(pred)
    if stated is None or not stated > max_heading_error_deg:
        return
    level, tilt30 = pred.get("level"), pred.get("tilt30")
    key = "tilt30" if tilt30 is not None and (level is None or tilt30 > level) else "level"   # the worst, judged
    at, parts, others = parts_text(pred, (key,), lag=False)
    others = f"; alternatives, the largest counted: {others}, not added" if others else ""
    lag = f"; the lag's {pred['from_lag']:.2f} deg comes on top, not judged" if pred.get("from_lag") else ""
    span = pred.get("assumed_dip") or {}
    dip = "" if "level" not in span else (
        f"; the dip is not measured, so it is judged at {span['dips_deg'][-1]:g} deg, the upper end of the "
        f"{span['dips_deg'][0]:g}-{span['dips_deg'][-1]:g} deg assumed (at {span['dips_deg'][0]:g} deg: "
        f"{max(span['level'][0], span['tilt30'][0]):.3g} deg); {span['how_to_measure']}")
    figure = (f"predicted heading error {stated:.3g} deg (at {at}, adding in quadrature: {parts}{others}) > "
              f"{max_heading_error_deg:g} deg{lag}{dip}")
    if name == "identity":   # the input kept as it stands, refused on its own prediction (pipeline.identity)
        raise IdentityRefused("the input as it stands (no fit beat it on held-back samples) describes the field too "
                         f"poorly: {figure}; record again away from steel and cables, fit a model by name (--model full, "
                         "sphere, ...: no identity check), or raise --max-heading-error")
    raise FitRefused(f"the data determine the {name} calibration too poorly: {figure}; {MORE_DATA}, or raise "
                     "--max-heading-error")


def require_samples(rec: Recording, model: str, recording: Recording) -> None:
    """``preprocess.require_samples`` for ``model`` on the cleaned ``rec``, its refusal as the input's kind needs it
    (``for_input``: a flight log too short for a hand-held fit names ``compasscal flight``)."""
    try:
        preprocess.require_samples(rec, samples.MIN_SAMPLES[model], model, samples.why_minimum(model))
    except FitRefused as refused:
        raise for_input(refused, recording) from None


def for_input(refused: FitRefused, recording: Recording) -> FitRefused:
    """A refusal of the finished calibration (``check_stated``'s, the last fall-back's) as the input's kind needs it:
    a flight log's names ``compasscal flight``."""
    hint = _flight_hint(recording)
    return FitRefused(f"{refused}{hint}") if hint else refused


__all__ = ["IdentityRefused", "TURN_ONLY_HINT_COVERAGE", "turn_only_hint", "no_model", "check_stated", "require_samples", "for_input"]
