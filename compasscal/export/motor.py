"""Motor / power compensation parameters for a calibration with an ``interference`` term.

compasscal's model: ``calibrated = W (raw - o - c s)`` = ``W (raw - o) - (W c) s``, ``c`` in the calibration's
units per A (or per unit throttle) in the raw frame.

ArduPilot (libraries/AP_Compass/AP_Compass_Backend.cpp ``correct_field``, 4.x)::

    mag += offsets; mag *= scale_factor; mag = mat * mag;          // the iron correction, body axes
    state.motor_offset = mot * _compass._thr;                      // COMPASS_MOTCT 1 (throttle 0-1), or
    state.motor_offset = mot * current;                            // COMPASS_MOTCT 2 (battery current, A)
    mag += state.motor_offset;                                     // added AFTER the matrix

so with the firmware's whole linear map on the raw reading ``L = mat E`` (E = COMPASS_ORIENTn's rotation, applied
before ``correct_field``) ``COMPASS_MOT{,2,3}_{X,Y,Z} = -L c`` in mGauss per A (per unit throttle), in the corrected
body frame; one ``COMPASS_MOTCT`` serves every compass.

PX4 (src/lib/sensor_calibration/Magnetometer.hpp ``Correct``; src/modules/sensors/vehicle_magnetometer/
VehicleMagnetometer.cpp sets the power)::

    return _rotation * (_scale * ((data + _power * _power_compensation) - _offset));
    float power = bat_stat.current_a * 0.001f; // current in [kA]        (CAL_MAG_COMP_TYP 2 / 3: battery 0 / 1)
    cal.UpdatePower(controls.control[actuator_controls_s::INDEX_THROTTLE]);  (CAL_MAG_COMP_TYP 1: throttle)

so ``CAL_MAGn_{X,Y,Z}COMP = -c`` in gauss per kA (current: -1000 c per A) or gauss per unit throttle, in the
sensor (raw) frame, *before* the scale and rotation. CAL_MAG_COMP_TYP is an INT32 parameter
(sensor_params_mag.c ``PARAM_DEFINE_INT32(CAL_MAG_COMP_TYP, 0)``).

Without an interference term, one rule for both firmwares (``onboard_fate``) on the onboard compensation the log
recorded for this compass (COMPASS_MOTCT 1/2 with a nonzero COMPASS_MOTn; CAL_MAG_COMP_TYP 1-3 with a nonzero
CAL_MAGn_*COMP). The readings fitted are the firmware's raw input without it: ArduPilot's MAG after the DataFlash
reader undid the logged MOfs (``motor_offset = mot * thr_or_curr``, zero at zero throttle/current:
AP_Compass_Backend ``apply_corrections``), PX4's ``sensor_mag``, logged before ``Correct`` adds ``power * COMP``. A
fit without the term puts the interference's mean over its readings into its offsets. So what decides is the
signal over the recording (provenance ``signal_range``, recorded by ``calibrate`` from the log's current/throttle):

* the onboard term's largest value there, ``|MOT| x max |signal|``, at most ``ZERO_SIGNAL_SHARE`` of the field
  (readings at ~zero current or throttle: a ground calibration with the motors off): the fit and the firmware's
  formula agree at that signal, and the onboard term stays valid in flight: it is kept (not written);
* larger (readings with substantial current: a flight log given to ``calibrate``): the offsets hold the term's
  mean already, and the onboard term kept would add it again: it is written as 0;
* range not recorded: a flight fit (motors running) is zeroed, a ground calibration (calibrate, vehicle) kept on
  the assumption that it was taken at zero power, and the file says so.

A flight fit that tested the term on held-back blocks and chose none writes 0 as well (the signal varied in it),
with COMPASS_MOTCT for that signal. Readings with the onboard calibration applied (``vehicle_magnetometer``) carry
the compensation already; PX4 export refuses such a residual (``compasscal.export.firmware_input``).
"""

from __future__ import annotations

import re

import numpy as np

from ..data.calibration import Calibration
from ..core.errors import ExportError, InputError
from ..data.provenance import ardupilot_parameter_slot, read_provenance
from ..data.recording import Recording
from .form import AutopilotForm
from .motor_evidence import heldout_with_without, term_evidence

#: the signal of each value of the firmwares' compensation type (0: off): ArduPilot COMPASS_MOTCT (AP_Compass.cpp:
#: 1 throttle 0-1, 2 battery current in A), PX4 CAL_MAG_COMP_TYP (sensor_params_mag.c: 1 throttle, 2 battery 0's
#: current, 3 battery 1's, in kA)
SIGNAL_OF = {"ardupilot": {1: "throttle", 2: "current"}, "px4": {1: "throttle", 2: "current", 3: "current"}}
#: the type written for a fit's signal: the first value of the signal (PX4's current: battery 0)
ARDUPILOT_MOTCT, PX4_COMP_TYP = ({signal: min(v for v, s in SIGNAL_OF[fw].items() if s == signal)
                                  for signal in ("throttle", "current")} for fw in ("ardupilot", "px4"))


#: the onboard compensation's largest value over the fitted readings, |MOT| x max |signal|, at most this share of the
#: field strength counts as none: a horizontal error of 0.5 % of F is at most ~0.6 deg of heading where the
#: horizontal field is half of F (dip 60 deg). An assumption, not set on recordings (no shared log has an active
#: onboard compensation): at F = 580 mGauss it allows 2.9 mGauss, e.g. |MOT| 6.9 mGauss/A at 0.4 A of idle current
ZERO_SIGNAL_SHARE = 0.005


def interference_signal(cal: Calibration) -> str | None:
    """"current", "throttle" or None (no interference term)."""
    return None if cal.interference is None else str(cal.interference["signal"])


def _coefficients(form: AutopilotForm) -> tuple[str | None, np.ndarray]:
    """The interference coefficients c of the firmware's raw input, in the form's unit per A / per unit throttle."""
    cal = form.source
    if cal.interference is None:
        return None, np.zeros(3)
    if (cal.metadata.get("flight") or {}).get("residual_mode"):
        raise ExportError("the calibration is a residual correction of an onboard-calibrated field: its "
                          "interference term is in the calibrated frame, not the sensor's; fit a log with the raw "
                          "field (ArduPilot MAG, PX4 sensor_mag at >= 5 Hz) to export motor compensation")
    c = np.asarray(cal.interference["coefficients"], dtype=np.float64) * form.unit_factor
    return str(cal.interference["signal"]), c


def onboard_motor_compensation(cal: Calibration) -> tuple[int, dict[str, float]] | None:
    """(COMPASS_MOTCT, every COMPASS_MOT* the log recorded) of the raw ArduPilot log ``cal`` was fitted to (the
    DataFlash reader undid the logged compensation, MOfs, before the fit); None when ``cal`` is not of such a log or
    the log does not record COMPASS_MOTCT."""
    prov = read_provenance(cal.metadata) or {}
    params = prov.get("onboard_parameters") or {}
    if prov.get("autopilot") != "ardupilot" or prov.get("onboard_calibration_applied") or "COMPASS_MOTCT" not in params:
        return None
    return int(params["COMPASS_MOTCT"]), {k: float(v) for k, v in params.items() if k.startswith("COMPASS_MOT")}


def log_compass_suffix(prov: dict) -> str:
    """The ArduPilot parameter suffix ("", "2", "3") of the log's compass: of its state slot (``parameter_slot``,
    whose COMPASS_MOTn the logged MOfs the reader undid was made with: since 4.1 the slot whose COMPASS_DEV_IDn is
    the MAG instance's COMPASS_PRIOn_ID), else (files without it) of its log instance, the same before 4.1."""
    slot = ardupilot_parameter_slot(prov)
    return "" if slot in (None, 0) else str(int(slot) + 1)


def _onboard_names(prov: dict) -> tuple[str, list[str]] | None:
    """(the type parameter, the X/Y/Z parameters) of the onboard compensation that acted on the raw readings of the
    log of provenance ``prov``; None for readings with the onboard calibration applied, or a PX4 slot not recorded.

    They are the log's compass's, whatever slot an export writes to (``--instance``): ArduPilot's COMPASS_MOTn of
    that compass (``log_compass_suffix``; the log records every compass's); PX4's CAL_MAGn_*COMP of the slot n
    whose CAL_MAGn_ID was the sensor's device id in the log (``calibration_slot``): the slot
    calibration::Magnetometer::ParametersUpdate reads the COMP from (FindCalibrationIndex by device id), and the
    only one the provenance keeps. That is the term the fitted readings were taken without, which decides whether
    the one on the vehicle may stay (``onboard_fate``)."""
    if prov.get("onboard_calibration_applied"):
        return None
    if prov.get("autopilot") == "ardupilot":
        return "COMPASS_MOTCT", [f"COMPASS_MOT{log_compass_suffix(prov)}_{a}" for a in "XYZ"]
    if prov.get("autopilot") == "px4" and prov.get("calibration_slot") is not None:
        return "CAL_MAG_COMP_TYP", [f"CAL_MAG{prov['calibration_slot']}_{a}COMP" for a in "XYZ"]
    return None


def _onboard_term(prov: dict) -> tuple[str, np.ndarray, str] | None:
    """(signal, the onboard compensation vector per unit signal in the firmware's unit -- ArduPilot mGauss per A or
    per unit throttle, PX4 gauss per A (COMP / 1000) or per unit throttle --, its description) that acted on the
    raw readings of the log of provenance ``prov`` (``_onboard_names``); None when off, zero or not recorded."""
    params = prov.get("onboard_parameters") or {}
    found = _onboard_names(prov)
    if found is None:
        return None
    typ_name, names = found
    typ = params.get(typ_name)
    if typ is None:
        return None
    signal = SIGNAL_OF[prov["autopilot"]].get(int(typ))
    raw = [float(params.get(n, 0.0)) for n in names]
    if signal is None or not any(raw):
        return None
    per = 1e-3 if prov["autopilot"] == "px4" and signal == "current" else 1.0       # gauss per kA -> per A
    described = f"{typ_name} {int(typ)}, " + ", ".join(f"{n} {v:g}" for n, v in zip(names, raw))
    return signal, np.array(raw) * per, described


def moved_onboard_term(form: AutopilotForm, written: list[str]) -> dict[str, float]:
    """The log's compass's onboard compensation, as the log stores it, under ``written`` (the X/Y/Z parameters of
    the slot the export writes) when that is another slot than the log's and the term is kept (``onboard_fate``
    "keep"): it is this compass's, and in the new slot the vehicle's values there would act instead (PX4's
    ParametersSave, too, writes a sensor's COMP with its calibration); {} otherwise."""
    prov = read_provenance(form.source.metadata) or {}
    found = _onboard_names(prov)
    if found is None or found[1] == written or onboard_fate(form)[0] != "keep":
        return {}
    params = prov.get("onboard_parameters") or {}
    return {w: float(params.get(n, 0.0)) for w, n in zip(written, found[1])}


def with_signal_range(prov: dict, path: str, rec: Recording) -> dict:
    """``prov`` with ``signal_range`` {signal, min, max} of the recording's current/throttle when the log's onboard
    compensation acts on this compass (``onboard_fate`` needs it; only then is the log read again); a log that does
    not record the signal is left without (its fate then assumed, and said)."""
    from ..io import recording_signal

    term = _onboard_term(prov)
    if term is None:
        return prov
    try:
        values = recording_signal(path, term[0], rec)
    except InputError:
        return prov
    values = values[np.isfinite(values)]
    if values.size == 0:
        return prov
    return {**prov, "signal_range": {"signal": term[0], "min": float(values.min()), "max": float(values.max())}}


def onboard_fate(form: AutopilotForm) -> tuple[str, str]:
    """What becomes of the onboard compensation of the compass exported when the fit has no interference term (the
    module docstring's rule, judged on the term that acted on the fitted readings, ``_onboard_term``): ("none", "")
    when there is none acting, else ("keep" | "zero", why, naming the recording's signal range)."""
    cal = form.source
    prov = read_provenance(cal.metadata) or {}
    term = _onboard_term(prov)
    if cal.interference is not None or term is None:
        return "none", ""
    signal, vec, described = term
    unit = "A" if signal == "current" else "(throttle 0-1)"
    rng = prov.get("signal_range")
    if isinstance(rng, dict) and rng.get("signal") == signal:
        lo, hi = float(rng["min"]), float(rng["max"])
        effect = float(np.linalg.norm(vec)) * max(abs(lo), abs(hi))
        limit = ZERO_SIGNAL_SHARE * form.field_strength
        where = (f"the recording's {signal} was {lo:.3g}-{hi:.3g} {unit}, where the onboard term ({described}) "
                 f"added at most {effect:.3g} {form.unit}")
        if effect <= limit:
            return "keep", (f"{where}, <= {100 * ZERO_SIGNAL_SHARE:g} % of the field ({limit:.3g}): readings at ~zero "
                            f"{signal}, where the fit and the firmware's formula agree, so the onboard term stays "
                            "valid for flight")
        return "zero", (f"{where}, > {100 * ZERO_SIGNAL_SHARE:g} % of the field ({limit:.3g}): the fit's offsets "
                        "hold that interference's mean, and the onboard term kept would add it again")
    if str(cal.model).startswith("flight-"):
        return "zero", (f"a flight fit (motors running): its offsets hold the interference's mean, and the onboard "
                        f"term ({described}) kept would add it again")
    return "keep", (f"the calibration does not record the {signal} of its readings: taken as a ground calibration at "
                    f"zero {signal} (motors off), where the onboard term ({described}) adds nothing, so it stays "
                    f"valid for flight; if the readings were taken with the motors running, fit them with compasscal "
                    "flight, which tests the term")


def tested_signal(cal: Calibration) -> tuple[str, float, float] | None:
    """(signal, best held-back residual with the term, best without, mGauss) when a flight fit tested an
    interference term on held-back blocks and chose none; None otherwise."""
    signal = (cal.metadata.get("flight") or {}).get("signal")
    if cal.interference is not None or signal not in ARDUPILOT_MOTCT or not cal.model.startswith("flight-"):
        return None
    pair = heldout_with_without(cal)   # the structure chosen, scored with and without the term
    return None if pair is None else (str(signal), *pair)


def _why_no_term(cal: Calibration, chosen_none: str = "") -> str:
    """Why a calibration has no interference term: the held-back test a flight fit made, else plainly none."""
    tested = tested_signal(cal)
    if tested is None:
        return "the fit has no interference term"
    return (f"the fit tested a {tested[0]} term on held-back blocks ({tested[1]:.1f} mGauss with it, {tested[2]:.1f} "
            f"without) and chose none{chosen_none}")


def ardupilot_motor_params(form: AutopilotForm, *, instance: int = 1,
                           shared_motct: int | None = None) -> dict[str, float]:
    """COMPASS_MOTCT and COMPASS_MOT{,2,3}_X/Y/Z for compass ``instance`` (1-3) of an ArduPilot form (mGauss, body
    axes): the fit's interference term; else zeros when the fit saw the field without compensation and the file
    must say so -- a flight fit that tested a current/throttle term on held-back blocks and chose none (COMPASS_MOTCT
    for that signal), or ``onboard_fate`` "zero" for the compensation the reader undid (readings with substantial
    current/throttle; COMPASS_MOTCT as it was): keeping the onboard COMPASS_MOTn would add a correction the fit did
    not account for. Otherwise nothing: a compensation valid at the readings' ~zero signal, or one the calibration
    knows nothing about, is left alone. ``shared_motct``: the COMPASS_MOTCT the file's other compasses write
    (``ExportOptions.shared_motct``), taken where this one writes zeros (which act alike per either signal)."""
    if instance not in (1, 2, 3):
        raise ExportError(f"ArduPilot has compasses 1-3, not {instance}")
    signal, c = _coefficients(form)
    sfx = "" if instance == 1 else str(instance)
    if signal is None:
        tested, onboard = tested_signal(form.source), onboard_motor_compensation(form.source)
        if tested is not None:
            motct = ARDUPILOT_MOTCT[tested[0]]
        elif onboard is not None and onboard_fate(form)[0] == "zero":
            motct = onboard[0]
        else:
            moved = moved_onboard_term(form, [f"COMPASS_MOT{sfx}_{axis}" for axis in "XYZ"])
            return {"COMPASS_MOTCT": float(onboard[0]), **moved} if moved and onboard is not None else {}
        motct = motct if shared_motct is None else shared_motct
        return {"COMPASS_MOTCT": float(motct), **{f"COMPASS_MOT{sfx}_{axis}": 0.0 for axis in "XYZ"}}
    mot = -(form.matrix @ form.rotation.matrix @ c)     # L = mat E, the firmware's map of the raw reading
    out: dict[str, float] = {"COMPASS_MOTCT": ARDUPILOT_MOTCT[signal]}
    out.update({f"COMPASS_MOT{sfx}_{axis}": float(v) for axis, v in zip("XYZ", mot)})
    return out


def ardupilot_motor_comment(form: AutopilotForm, params: dict[str, float], instance: int,
                            written: tuple[int, ...] = (), motor_written: tuple[int, ...] | None = None
                            ) -> tuple[list[str], list[str]]:
    """(comment lines, warnings) about COMPASS_MOTCT / COMPASS_MOTn (see ``ardupilot_motor_params``); ExportError
    where the COMPASS_MOTCT written differs from the log's while another compass has a nonzero COMPASS_MOTn the
    file does not write (``written``: the compasses the same file writes; ``motor_written``: those of them writing
    their COMPASS_MOTn, default all): that term would stay on the vehicle and apply per the other signal."""
    sfx = "" if instance == 1 else str(instance)
    onboard = onboard_motor_compensation(form.source)
    fate, fate_why = onboard_fate(form)
    if f"COMPASS_MOT{sfx}_X" not in params:
        if fate == "keep":
            return [f"# COMPASS_MOTCT and COMPASS_MOT{sfx}_* are left as they are (not written): the fit has no "
                    f"interference term; {fate_why}."], []
        if onboard is not None and onboard[0] == 0:
            return [f"# COMPASS_MOTCT was 0 in the log (motor compensation off) and the fit tested no interference "
                    f"term: COMPASS_MOTCT and COMPASS_MOT{sfx}_* are not written (with COMPASS_MOTCT 0 they do "
                    "nothing)."], []
        return ["# COMPASS_MOTCT and COMPASS_MOT* (motor compensation) are not written: the fit has no interference "
                "term and does not record the compensation its readings were taken with, so the vehicle's stay as "
                "they are."], []
    motct = int(params["COMPASS_MOTCT"])
    per = "A of battery current" if motct == 2 else "unit of throttle (0..1)"
    head = f"#   field += COMPASS_MOT{sfx} * (COMPASS_MOTCT {motct}: mGauss per {per}); "
    log_sfx = log_compass_suffix(read_provenance(form.source.metadata) or {})   # the log's compass's
    if form.source.interference is not None:
        why = "set from the fit's interference term."
    elif fate == "keep" and any(params[f"COMPASS_MOT{sfx}_{a}"] for a in "XYZ"):
        why = (f"COMPASS_MOT{sfx} = the log's COMPASS_MOT{log_sfx}, this compass's motor compensation, moved with it "
               f"to compass {instance}, where the vehicle's COMPASS_MOT{sfx} would act instead: the fit has no "
               f"interference term; {fate_why}.")
    else:
        why = f"COMPASS_MOT{sfx} = 0: " + _why_no_term(form.source, ", so no interference is worth compensating")
        if onboard is not None and onboard[0] == 0:
            why += ("; the log was recorded with motor compensation off (COMPASS_MOTCT 0), so the fit saw the field "
                    "uncompensated: zero is what it accounts for.")
        elif onboard is not None:
            logged = ", ".join(f"{k[-1]} {v:g}" for k, v in sorted(onboard[1].items())
                               if k.startswith(f"COMPASS_MOT{log_sfx}_")) or "not recorded"
            why += (f"; the log was recorded with COMPASS_MOTCT {onboard[0]} and COMPASS_MOT{log_sfx} {logged}, whose "
                    "correction (the logged MOfs) the reader undid before the fit, so the offsets are for the field "
                    "without compensation" + (f"; {fate_why}." if fate == "zero" else "."))
    lines = [head + why + " COMPASS_MOTCT is shared by every compass: the other compasses' COMPASS_MOT* must be for "
             "the same signal"]
    if form.source.interference is not None:   # mot = -(mat E) c (ardupilot_motor_params), the fit's c in its units
        lines.append(term_evidence(form.source, -(form.matrix @ form.rotation.matrix) * form.unit_factor,
                                   [f"COMPASS_MOT{sfx}_{a}" for a in "XYZ"], f"mGauss per {per}"))
    if onboard is not None:
        refuse_type_change("ardupilot", onboard[0], motct, onboard[1], (instance,), written,
                           written if motor_written is None else motor_written)
    return lines, []


#: per firmware: the shared compensation type parameter, and a compass's X/Y/Z term parameters (its number, axis)
_TYPE_NAME = {"ardupilot": "COMPASS_MOTCT", "px4": "CAL_MAG_COMP_TYP"}
_TERM_NAME = {"ardupilot": re.compile(r"COMPASS_MOT(\d?)_([XYZ])$"), "px4": re.compile(r"CAL_MAG(\d)_([XYZ])COMP$")}


def _term_label(firmware: str, compass: int | None) -> str:
    """The name of compass ``compass``'s term (None: of any, "n")."""
    number = "n" if compass is None else "" if compass == 1 and firmware == "ardupilot" else str(compass)
    return f"COMPASS_MOT{number}" if firmware == "ardupilot" else f"CAL_MAG{number}_*COMP"


def refuse_type_change(firmware: str, logged: int, new: int, params: dict[str, float], own: tuple[int, ...],
                       written: tuple[int, ...], motor_written: tuple[int, ...]) -> None:
    """ExportError naming the other compasses' nonzero terms (ArduPilot COMPASS_MOTn, PX4 CAL_MAGn_*COMP, as the
    log recorded them in ``params``) that a change of the shared type parameter (COMPASS_MOTCT, CAL_MAG_COMP_TYP)
    from ``logged`` to ``new`` would make act per the new signal (a term per unit throttle applied per ampere, tens
    of amps; PX4 2 -> 3 another battery's current), unless they are zero or the file writes them too
    (``motor_written``). ``own``: this compass's numbers (the slot written, and PX4's slot in the log). A compass of
    the file (``written``) whose fit keeps its onboard term writes none, so its term counts as the vehicle's."""
    if logged == new:
        return
    terms: dict[int, list[float]] = {}
    for name, value in sorted(params.items()):
        found = _TERM_NAME[firmware].match(name)
        # a PX4 slot whose CAL_MAGm_ID is 0 is unused: PX4 matches slots to sensors by that id (Utilities.cpp
        # FindCurrentCalibrationIndex, device id 0 matches none), so its terms act on no magnetometer
        if found is not None and not (firmware == "px4" and params.get(f"CAL_MAG{found.group(1)}_ID") == 0):
            terms.setdefault(int(found.group(1) or 1), []).append(float(value))
    active = {k: v for k, v in terms.items() if any(v) and k not in own and k not in motor_written}
    if not active:
        return
    typ, signals = _TYPE_NAME[firmware], SIGNAL_OF[firmware]
    names = {0: "off", **signals}
    shown = "; ".join(f"{_term_label(firmware, k)} ({', '.join(f'{v:g}' for v in values)})"
                      for k, values in active.items())
    written_for = (ARDUPILOT_MOTCT if firmware == "ardupilot" else PX4_COMP_TYP).get(signals.get(logged, ""))
    refit = (f"refit this compass with --signal {signals[logged]} (the log's {typ} {logged})"
             if written_for == logged else "refit this compass without the term (--signal none)")
    # compasses of the file writing no term: their fits kept the onboard term
    kept = [k for k in active if k in written]
    together = (f"compass {', '.join(map(str, kept))} of this file writes no {_term_label(firmware, None)} (its "
                "fit has no interference term and keeps the onboard one, which stays on the vehicle): fit it with "
                "compasscal flight, which tests the term" if kept else
                "export every compass's calibration together (flight --instance all, then export --instance all)")
    per = "A" if signals.get(new) == "current" else "unit throttle"
    per += " of another battery" if signals.get(logged) == signals.get(new) else ""   # PX4 CAL_MAG_COMP_TYP 2 <-> 3
    raise ExportError(f"{typ} would change from {logged} ({names.get(logged, '?')}, in the log) to {new} "
                      f"({names.get(new, '?')}), one for every compass, and the log's nonzero {shown} of another "
                      f"compass would then act per {per}; nothing written: {together}, or {refit}")


def onboard_power_compensation(prov: dict) -> tuple[int | None, dict[str, float]] | None:
    """(CAL_MAG_COMP_TYP, None when not recorded; the compass's CAL_MAGn_{X,Y,Z}COMP by axis) of the raw PX4
    ``sensor_mag`` log of provenance ``prov`` (``read_provenance``); None when ``prov`` is not of such a log or the
    log does not record that compass's CAL_MAGn_*COMP (its slot unknown)."""
    slot = prov.get("calibration_slot")
    if prov.get("autopilot") != "px4" or prov.get("onboard_calibration_applied") or slot is None:
        return None
    params = prov.get("onboard_parameters") or {}
    comp = {a: float(params[f"CAL_MAG{slot}_{a}COMP"]) for a in "XYZ" if f"CAL_MAG{slot}_{a}COMP" in params}
    if not comp:
        return None
    typ = params.get("CAL_MAG_COMP_TYP")
    return (None if typ is None else int(typ)), comp


def px4_zeroes_compensation(form: AutopilotForm) -> bool:
    """Whether a PX4 export of ``form`` (no interference term) writes its slot's CAL_MAGn_*COMP = 0: a flight fit of
    raw readings that tested a term on held-back blocks and chose none, or ``onboard_fate`` "zero"; never for
    readings with the onboard calibration applied."""
    cal = form.source
    if cal.interference is not None or (cal.metadata.get("flight") or {}).get("residual_mode"):
        return False
    prov = read_provenance(cal.metadata) or {}
    if prov.get("onboard_calibration_applied"):
        return False
    tested = str(cal.model).startswith("flight-") and tested_signal(cal) is not None
    return tested or onboard_fate(form)[0] == "zero"


def px4_motor_params(form: AutopilotForm, *, index: int = 0) -> dict[str, float]:
    """CAL_MAG_COMP_TYP (int) and CAL_MAG{index}_X/Y/ZCOMP (index 0-3) of a PX4 form (gauss, sensor axes) from the
    fit's interference term; without one, CAL_MAG{index}_*COMP = 0 when ``px4_zeroes_compensation`` (the shared
    CAL_MAG_COMP_TYP is not touched: zeros make this compass ignore it), the log's slot's values for another slot
    (``moved_onboard_term``), else nothing."""
    if index not in (0, 1, 2, 3):
        raise ExportError(f"PX4 has magnetometer calibration slots 0-3, not {index}")
    signal, c = _coefficients(form)
    if signal is None:
        names = [f"CAL_MAG{index}_{a}COMP" for a in "XYZ"]
        return dict.fromkeys(names, 0.0) if px4_zeroes_compensation(form) else moved_onboard_term(form, names)
    comp = -c * (1000.0 if signal == "current" else 1.0)     # gauss per kA: PX4 feeds current_a * 0.001
    out: dict[str, float] = {"CAL_MAG_COMP_TYP": PX4_COMP_TYP[signal]}
    out.update({f"CAL_MAG{index}_{axis}COMP": float(v) for axis, v in zip("XYZ", comp)})
    return out


def px4_motor_comment(form: AutopilotForm, params: dict[str, float], index: int, written: tuple[int, ...] = (),
                      motor_written: tuple[int, ...] | None = None) -> list[str]:
    """The comment lines about CAL_MAG_COMP_TYP / CAL_MAG{index}_*COMP (see ``px4_motor_params``); ExportError
    where the CAL_MAG_COMP_TYP written differs from the log's while another slot's CAL_MAGn_*COMP is nonzero in the
    log and not written by the file (``written``, ``motor_written``: as ``ardupilot_motor_comment``'s)."""
    cal = form.source
    name = f"CAL_MAG{index}_*COMP"
    prov = read_provenance(cal.metadata) or {}
    onboard = onboard_power_compensation(prov)
    slot = prov.get("calibration_slot")   # the log's slot of this compass
    logged = "" if onboard is None else (
        f"the log's CAL_MAG{slot}_*COMP {', '.join(f'{a} {v:g}' for a, v in onboard[1].items())}, CAL_MAG_COMP_TYP "
        f"{'not recorded' if onboard[0] is None else onboard[0]}")
    if "CAL_MAG_COMP_TYP" in params:
        typ = int(params["CAL_MAG_COMP_TYP"])
        logged_typ = (prov.get("onboard_parameters") or {}).get("CAL_MAG_COMP_TYP")
        if logged_typ is not None and not prov.get("onboard_calibration_applied"):
            refuse_type_change("px4", int(logged_typ), typ, prov.get("onboard_parameters") or {},
                               (index,) if slot is None else (index, int(slot)), written,
                               written if motor_written is None else motor_written)
        per = "kA of battery 0 current" if typ == 2 else "unit of throttle (0..1)"
        # comp = -c (x1000 per kA for current, px4_motor_params), the fit's c in its units
        to_written = -np.eye(3) * form.unit_factor * (1000.0 if typ == 2 else 1.0)
        return [f"#   data += {name} * power (CAL_MAG_COMP_TYP {typ}: gauss per {per}), from the fit's interference "
                "term; CAL_MAG_COMP_TYP is shared by every magnetometer",
                term_evidence(cal, to_written, [f"CAL_MAG{index}_{a}COMP" for a in "XYZ"], f"gauss per {per}")]
    fate, fate_why = onboard_fate(form)
    if fate == "keep" and any(params.get(f"CAL_MAG{index}_{a}COMP") for a in "XYZ"):
        return [f"# {name} = {logged}: this compass's power compensation, moved with it to CAL_MAG{index}, where the "
                f"vehicle's {name} would act instead; CAL_MAG_COMP_TYP is left as it is; {fate_why}"]
    if f"CAL_MAG{index}_XCOMP" in params:
        why = f"#   data += {name} * power: {name} = 0: " + _why_no_term(cal) + "; "
        why += ("its readings were raw sensor_mag, logged before PX4 adds the compensation (VehicleMagnetometer), so "
                + (fate_why if fate == "zero" else "it describes the field in flight without compensation and its "
                   "offsets hold the interference's mean: the onboard values kept would add a correction the fit "
                   "did not account for") + (f" ({logged})" if logged else "") + ". CAL_MAG_COMP_TYP is left as it "
                "is (shared; zeros make this compass ignore it)")
        return [why]
    if cal.interference is None and str(cal.model).startswith("flight-") and onboard is not None and fate == "none":
        return [f"# {name} not written: the log had the power compensation off for this compass ({logged}) and "
                "the fit has no interference term: the readings were uncompensated, as the fit assumes"]
    if fate == "keep":
        return [f"# {name} and CAL_MAG_COMP_TYP are left as they are ({logged}): PX4 adds them to raw sensor_mag, "
                f"the readings fitted here; {fate_why}"]
    return [f"# {name} and CAL_MAG_COMP_TYP (power compensation) are not written: the fit has no interference term"
            + (f" and the log had none ({logged})" if onboard is not None else
               " and does not record the compensation of its readings") + ", so the vehicle's stay as they are"]
