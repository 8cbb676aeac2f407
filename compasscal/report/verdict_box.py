"""The verdict box's shared parts: the export commands that work for a calibration (tried here), for every page
that ends in a calibration file (calibrate, flight, vehicle) or reads one (heading)."""

from __future__ import annotations

import shlex

from ..core.errors import ExportError
from ..export import ExportOptions, export_text
from ..export.compass import compass_identity
from ..export.rotation import PredictedErrorRefused, RotationLossError
from .page import esc, field_vector

#: a field strength in gauss typical of the Earth, to try an export of a calibration in raw counts: the rotation
#: the firmware cannot carry costs the same heading whatever the scale
_TRIAL_GAUSS = 0.5


def export_step(cal, fmt: str, label: str, cal_arg: str, out_name: str) -> str:
    """The export command that works for this calibration: tried here, so that it asks for --rotation custom when
    the nearest orientation entry would cost more heading than export allows, and says so when export refuses."""
    counts = cal.units == "counts"
    options = " --counts-per-gauss LSB_PER_GAUSS" if counts else ""
    trial = float(cal.field_strength) / _TRIAL_GAUSS if counts else None
    note = ""
    try:
        try:
            export_text(cal, fmt, counts_per_gauss=trial)
        except PredictedErrorRefused as err:   # accepted at a higher limit: export judges it at that limit too
            export_text(cal, fmt, counts_per_gauss=trial, options=ExportOptions(max_heading_error_deg=err.needed_deg))
            options += f" --max-heading-error {err.needed_deg:g}"
            note = (" (the calibration's own predicted heading error is above the default --max-heading-error: "
                    "the firmware will apply it)")
    except RotationLossError:
        try:
            export_text(cal, fmt, counts_per_gauss=trial, options=ExportOptions(rotation="custom"))
            options += " --rotation custom"
            note = " (the nearest orientation entry would leave out more heading than allowed: the exact rotation)"
        except RotationLossError as err:
            return f"{label}: export refuses this calibration: {esc(err)}"
        except ExportError as err:
            if not counts:
                return f"{label}: export refuses this calibration: {esc(err)}"
    except ExportError as err:
        if not counts:  # with the real scale unknown, a limit on the offsets cannot be judged here
            return f"{label}: export refuses this calibration: {esc(err)}"
    return f"{label}: <code>compasscal export {esc(cal_arg)} --format {fmt}{options} -o {out_name}</code>{note}"


def export_steps(cal, calibration_path: str | None) -> list[str]:
    """The ArduPilot and PX4 export commands for ``cal`` saved at ``calibration_path`` (each tried here; only the
    firmware of the log when the calibration records one). The compass slot comes from the file: no --instance to
    get wrong; the output is named after that slot."""
    cal_arg = shlex.quote(calibration_path or "cal.json")
    who = compass_identity(cal)
    steps = []
    for fmt, label, ext in (("ardupilot", "ArduPilot", "param"), ("px4", "PX4", "params")):
        if who.autopilot not in (None, fmt):
            continue
        slot = who.slot(fmt)
        name = f"compass.{ext}" if slot is None else (f"compass{slot}.{ext}" if fmt == "ardupilot"
                                                      else f"cal_mag{slot}.{ext}")
        steps.append(export_step(cal, fmt, label, cal_arg, name))
    return steps


def export_all_step(cals: list, paths: list[str], custom: bool = False) -> str | None:
    """One command writing every compass into one parameter file (``--instance all``), when they share a
    firmware recorded in their files (``custom``: one of them needs the exact rotation)."""
    firmware = {compass_identity(c).autopilot for c in cals}
    if len(cals) < 2 or len(firmware) != 1 or None in firmware:
        return None
    fmt = firmware.pop()
    files = " ".join(shlex.quote(p) for p in paths)
    rotation = " --rotation custom" if custom else ""
    return (f"All compasses in one file: <code>compasscal export {esc(files)} --format {fmt} --instance all"
            f"{rotation} -o "
            f"compasses.{'param' if fmt == 'ardupilot' else 'params'}</code>")


def offsets_and_interference(cal) -> str:
    """The calibration's offsets (in its unit, with ``page.field_text``'s decimals) and interference coefficients
    (4 significant digits: per A or per unit throttle), as every verdict box states them."""
    coeff = ("interference coefficients (" + ", ".join(f"{float(v):.4g}" for v in cal.interference["coefficients"])
             + f") {cal.interference.get('units', '')}" if cal.interference is not None
             else "no interference term (motor compensation left as it is on export)")
    return f"offsets {field_vector(cal.offset, cal.units)} {cal.units}; {coeff}"


def calibration_facts(cal, limit_deg: float | None = None) -> list[str]:
    """The key figures of a calibration for a verdict box (trusted HTML): offsets, interference coefficients and
    the predicted heading error against the limit (``compasscal.quality.verdict``)."""
    from ..quality.verdict import heading_verdict

    return [f"Model {esc(cal.model)}; {esc(offsets_and_interference(cal))}.",
            esc(heading_verdict(cal.quality, limit_deg).sentence()) + "."]
