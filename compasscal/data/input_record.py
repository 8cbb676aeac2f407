"""What a calibration records about the readings it was fitted to: the axis mappings they were read with
(``input_axes``: apply and heading refuse readings mapped otherwise) and their provenance (``data.provenance``: the
log, the sensor instance, its onboard calibration and the same mapping, which export reads to say what the firmware
must be given). One code path for every command that calibrates readings mapped with --axes / --accel-axes
(calibrate, vehicle, live, fleet's calibrate job), so that a file records its mapping alike whichever wrote it.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Callable

from .calibration import Calibration
from .provenance import provenance_from_recording
from .recording import Recording

#: adds the range of the signal an autopilot's onboard motor compensation acts on to a provenance:
#: (provenance, path of the log, recording) -> provenance (``export.motor.with_signal_range``, a layer above)
SignalRange = Callable[[dict[str, Any], str, Recording], dict[str, Any]]


def axes_used(mag_axes: str | None, accel_axes: str | None) -> dict[str, str]:
    """The mappings readings were read with: --axes (default frd) and --accel-axes (default: --axes')."""
    mag = mag_axes or "frd"
    return {"mag": mag, "accel": accel_axes or mag}


def with_input_record(cal: Calibration, rec: Recording, axes: dict[str, str], path: str | None = None,
                      signal_range: SignalRange | None = None) -> Calibration:
    """``cal`` with ``input_axes`` = ``axes`` and the provenance of ``rec`` (the readings as read, from the file
    ``path``) mapped with them. ``signal_range`` is asked only for an ArduPilot or PX4 log, whose onboard motor
    compensation may act (it reads the log again, and its module is imported only then: on a 1e6-row CSV that
    import was ~0.15 s of a 1.5 s calibrate, issue 23)."""
    prov = provenance_from_recording(rec, axes)
    if signal_range is not None and path and prov.get("autopilot") in ("ardupilot", "px4"):
        prov = signal_range(prov, path, rec)
    return replace(cal, metadata={**(cal.metadata or {}), "input_axes": dict(axes), "provenance": prov})


__all__ = ["SignalRange", "axes_used", "with_input_record"]
