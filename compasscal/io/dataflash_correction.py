"""ArduPilot's compass correction (``AP_Compass_Backend::correct_field``) as the DataFlash and tlog readers undo
it: COMPASS_SCALEn as the firmware's check applies it (``applied_scale``, the one rule the identity export restates
too) and the inversion of offsets, scale and matrix (``undo_correction``). See ``compasscal.io.dataflash`` for what
ArduPilot logs."""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError

#: ArduPilot's COMPASS_MIN/MAX_SCALE_FACTOR (CompassCalibrator.h): the range have_scale_factor accepts
SCALE_RANGE = (0.85, 1.4)


def _suffix(instance: int) -> str:
    """Parameter-name suffix of a compass: COMPASS_OFS_X, COMPASS_OFS2_X, COMPASS_OFS3_X (AP_Compass.cpp var_info)."""
    return "" if instance == 0 else str(instance + 1)


def _scale_if_checked(own: float, checked_scale: float) -> float:
    """have_scale_factor's rule: ``own`` is applied when the scale the check reads is in SCALE_RANGE, else 1."""
    return own if SCALE_RANGE[0] <= checked_scale <= SCALE_RANGE[1] else 1.0


def applied_scale(params: dict[str, float], slot: int,
                  refuse_zero: tuple[type[Exception], str] | None = None) -> tuple[float, int | None]:
    """(the factor correct_field multiplies state slot ``slot``'s field by, the slot whose COMPASS_SCALEn the check
    read). With ``refuse_zero`` = (error class, what to name), a factor of 0 (a never-set COMPASS_SCALEn applied
    because another compass's scale passed the check) is raised as that error in one line: the log holds no field.
    ArduPilot 4.1+ indexes the check by *priority* with the state index (AP_Compass_Backend.cpp,
    AP_Compass.cpp)::

        void AP_Compass_Backend::correct_field(Vector3f &mag, uint8_t i)
            Compass::mag_state &state = _compass._state[Compass::StateIndex(i)];
            if (_compass.have_scale_factor(i)) { mag *= state.scale_factor; }
        bool Compass::have_scale_factor(uint8_t i) const
            StateIndex id = _get_state_id(Priority(i));
            if (id >= COMPASS_MAX_INSTANCES || _state[id].scale_factor < COMPASS_MIN_SCALE_FACTOR ||
                _state[id].scale_factor > COMPASS_MAX_SCALE_FACTOR) { return false; }
        // _get_state_id: COMPASS_MAX_INSTANCES when _priority_did_list[priority] == 0 or no state has that id

    Slot k's own scale is applied when that of priority k+1's compass (the slot whose COMPASS_DEV_IDn is
    COMPASS_PRIO{k+1}_ID) is in 0.85..1.4, never without one. Before 4.1 (no COMPASS_PRIOn_ID) the slot's own is
    checked; ``_reorder_compass_params`` (newer firmware, at boot) usually makes slot k priority k."""
    own = float(params.get(f"COMPASS_SCALE{_suffix(slot)}", 0.0))
    checked: int | None = slot
    if any(k.startswith("COMPASS_PRIO") for k in params):
        prio = params.get(f"COMPASS_PRIO{slot + 1}_ID")
        checked = next((j for j in range(3) if prio and params.get(f"COMPASS_DEV_ID{_suffix(j)}") == prio), None)
    if checked is None:
        return 1.0, None
    factor = _scale_if_checked(own, float(params.get(f"COMPASS_SCALE{_suffix(checked)}", 0.0)))
    if factor == 0.0 and refuse_zero is not None:
        error, name = refuse_zero
        sfx = _suffix(slot)
        raise error(f"{name}: ArduPilot multiplied this compass's field by COMPASS_SCALE{sfx} = 0 (its check reads "
                    f"priority {slot + 1}'s scale), so the log holds no field to undo or restate; set "
                    f"COMPASS_SCALE{sfx} (or recalibrate) and log again")
    return factor, checked


def undo_correction(logged: np.ndarray, logged_ofs: np.ndarray, mot: np.ndarray, params: dict[str, float],
                     instance: int, name: str) -> tuple[np.ndarray, dict, list[str]]:
    """Invert AP_Compass_Backend::correct_field: raw = mat^-1 (logged - mot) / scale - offsets (vectorised)."""
    sfx = _suffix(instance)
    notes: list[str] = []

    def vec(stem: str, default: float | None) -> np.ndarray | None:
        keys = [f"COMPASS_{stem}{sfx}_{a}" for a in "XYZ"]
        if all(k in params for k in keys):
            return np.array([params[k] for k in keys])
        return None if default is None else np.full(3, default)

    ofs_param = vec("OFS", None)
    dia = vec("DIA", 1.0)
    odi = vec("ODI", 0.0)
    assert dia is not None and odi is not None  # they have defaults
    if np.all(dia == 0):  # correct_field resets all-zero diagonals to 1
        dia = np.ones(3)
    scale = params.get(f"COMPASS_SCALE{sfx}", 0.0)
    # the priority-indexed check (``applied_scale``), said when it differs from the check of this compass's own
    scale_used, checked = applied_scale(params, instance, refuse_zero=(InputError, name))
    if scale_used != _scale_if_checked(scale, scale):
        read = "none" if checked is None else f"COMPASS_SCALE{_suffix(checked)}"
        notes.append(f"{name}: COMPASS_SCALE{sfx} ({scale:g}) undone as {scale_used:g}: ArduPilot's check reads "
                     f"the scale of priority {instance + 1}'s compass ({read}), not this compass's")
    mat = np.array([[dia[0], odi[0], odi[1]], [odi[0], dia[1], odi[2]], [odi[1], odi[2], dia[2]]])
    if abs(np.linalg.det(mat)) < 1e-9:
        raise InputError(f"{name}: COMPASS_DIA{sfx}/ODI{sfx} form a singular matrix; cannot undo the onboard "
                         "calibration")
    if ofs_param is None:
        offsets = logged_ofs
        notes.append(f"{name}: no COMPASS_OFS{sfx}_* parameters in the log; using the logged (integer) offsets")
    else:
        # PARM holds full precision; the logged OfsX is the same value truncated to int16 unless the offsets were
        # changed in flight (COMPASS_LEARN), when the per-sample logged value is the one that was applied.
        same = np.all(np.abs(logged_ofs - np.trunc(ofs_param)) <= 1.0, axis=1)
        offsets = np.where(same[:, None], ofs_param[None, :], logged_ofs)
        if not np.all(same):
            notes.append(f"{name}: compass offsets changed during the log (learning?); {int(np.sum(~same))} "
                         "samples undone with their logged integer offsets")
    raw = np.linalg.solve(mat, (logged - mot).T).T / scale_used - offsets
    onboard = {
        "autopilot": "ardupilot", "units": "mgauss", "instance": instance, "applied": False, "undone": True,
        "parameters": {k: v for k, v in params.items() if k.startswith("COMPASS_")},
        "offsets": (ofs_param if ofs_param is not None else logged_ofs[0]).tolist(),
        "diagonals": dia.tolist(), "offdiagonals": odi.tolist(), "scale": float(scale),
        "scale_applied": bool(scale_used == scale),
        "motor_offset_nonzero": bool(np.any(mot != 0)),
    }
    return raw, onboard, notes
