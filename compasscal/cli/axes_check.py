"""Whether readings are mapped as those a calibration was fitted to (``require_same_axes``, which apply and heading
run): a mapping that differs is wrong in every sample, as a unit is. Apart from ``cli.common`` (which re-exports it)
by meaning and size."""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from ..core.errors import InputError
from ..data.axes import ACCEL_SIGNS, describe_axes, parse_axes
from ..data.input_record import SPECIFIC_FORCE, axes_used, read_sign, recorded_sign, then_sign
from ..data.provenance import TEXT_STREAM_FORMAT, log_relative_axes, recorded_axes


def input_axes(args: argparse.Namespace) -> dict[str, str]:
    """The axis mappings the input was read with (stored in the calibration file, checked when it is applied)."""
    return axes_used(args.mag_axes, args.accel_axes)


def require_same_axes(calibration, args: argparse.Namespace, input_format: str = "csv",
                      extracted: dict | None = None, accel_tilts: bool = True) -> None:
    """InputError (one line, naming the mapping the calibration was fitted with) where the readings are mapped
    differently from those it was fitted to: it is then wrong in every sample, as a unit mismatch is. Mappings are
    compared as the rotations they are (``flu`` = ``x,-y,-z`` = ``nwu``), relative to what a reader gives
    (``input_format``: the recording's ``metadata["format"]``, against the calibration's provenance
    ``source_format``). Readings of one kind are the same sensor's axes to the mapping: refused. A CSV (or a live
    text stream) and a log are not of one kind (a log's reader gives the autopilot's axes, a CSV its writer's, which
    are the log's only when the table was exported from it): a mapping that differs across them is warned about
    (one line, the same mappings named), never silently passed. A table ``compasscal extract`` wrote is the log's
    readings mapped with the sidecar's ``remapped`` (``extracted``: its ``EXTRACTED_LOG`` record), so it is judged as
    that log read with that mapping followed by the options'; the provenance's mapping of one is the one relative to
    the log. A file without ``input_axes`` (older, or of another tool) is not checked. The accelerometer's sign
    (--accel-sign) is judged as a mapping of readings of one kind is (``_require_same_sign``), and such a table's
    compass, by the device id its sidecar records, as a log's is (``heading.stream``). ``accel_tilts``: whether an
    accelerometer tilts anything here (False for readings without one, or ``heading --tilt level``): the sign then
    mirrors nothing and is not judged."""
    from ..heading.stream import require_same_compass_of_table

    require_same_compass_of_table(calibration, extracted)
    found = (calibration.metadata or {}).get("provenance")
    prov: dict = found if isinstance(found, dict) else {}
    stored = recorded_axes(calibration.metadata)
    if stored is None:   # absent, or not what compasscal writes: not checked (as an older file)
        return
    given = input_axes(args)
    for spec in given.values():
        parse_axes(spec)   # a bad --axes is refused with its own message (parse_axes')
    extract = extracted if isinstance(extracted, dict) else {}
    log, remapped = extract.get("metadata"), dict(extract.get("remapped") or {})
    of_source = _relative_to_source(prov, log if isinstance(log, dict) else {})
    fitted_kind = _reading_kind(prov.get("source_format") or "csv") if of_source else "csv"
    relative = ""
    if isinstance(log, dict) and of_source:
        # the source's readings (a log's or a CSV's) mapped: relative to the source, as the provenance of the source
        # (or of its table) records them
        given, input_format = log_relative_axes(remapped, given), str(log.get("format") or "csv")
        relative = (f" (relative to the recording the table was extracted from, with --axes "
                    f"{remapped.get('axes') or 'frd'} --accel-axes {remapped.get('accel_axes') or remapped.get('axes') or 'frd'})")
    if accel_tilts and fitted_kind == _reading_kind(input_format):
        _require_same_sign(calibration.metadata, getattr(args, "accel_sign", None),
                           log if isinstance(log, dict) and of_source else None)
    if all(_same_mapping(stored[k], given[k]) for k in ("mag", "accel")):
        table = "" if relative or fitted_kind == _reading_kind(input_format) else \
            _as_the_table(calibration.metadata, prov, given)
        if table and "nothing to change" not in table:   # the log's mapping, which maps a copy of the table twice
            warnings.warn(f"these readings are mapped with --axes {given['mag']} --accel-axes {given['accel']} as the "
                          f"log's readings the calibration was fitted to; {table}they are as fitted",
                          stacklevel=2)
        return
    said = (f"the calibration was fitted to readings mapped with --axes {stored['mag']} --accel-axes "
            f"{stored['accel']}, these are read with --axes {given['mag']} --accel-axes {given['accel']}{relative}")
    fix = f"pass --axes {_option(stored['mag'])} --accel-axes {_option(stored['accel'])}"
    if relative:   # the options map the table, which is its source mapped already: the fix undoes that first
        undo = (_undo(stored["mag"], remapped.get("axes")),
                _undo(stored["accel"], remapped.get("accel_axes") or remapped.get("axes")))
        fix = ("drop --axes and --accel-axes (the table is mapped already)" if undo == ("x,y,z", "x,y,z")
               else f"pass --axes {_option(undo[0])} --accel-axes {_option(undo[1])}")
    if fitted_kind == _reading_kind(input_format):
        raise InputError(f"{said}, which makes every calibrated sample wrong: {fix} (or recalibrate with the mapping "
                         "you mean)")
    fitted_as = str(prov.get("source_format") or "csv") if of_source else "csv"
    table = _as_the_table(calibration.metadata, prov, given if not relative else input_axes(args))
    warnings.warn(f"{said} ({fitted_as} readings then {input_format}): {table}if these hold the same readings as "
                  f"those (a table exported from the log, or the log of the table), every calibrated sample is wrong: "
                  f"{fix}; if their axes differ from those, map them so that the readings given are the fitted "
                  "ones'", stacklevel=2)


def _require_same_sign(metadata: dict, accel_sign: str | None, log: dict | None) -> None:
    """InputError (one line, naming --accel-sign) where readings of the kind a calibration was fitted to are read
    with the other accelerometer sign: the tilt it gives every sample is mirrored, and so is every tilt-compensated
    heading, as with a wrong mapping. ``log``: the sidecar's metadata of the log a table was extracted from, when the
    calibration is judged relative to that log (the table's sign is then extract's followed by the option's). A
    file that records no sign (older, or fitted without an accelerometer) is not checked."""
    stored = recorded_sign(metadata)
    if stored is None:
        return
    if stored not in ACCEL_SIGNS:
        raise InputError(f"the calibration's accelerometer sign {str(stored)!r} is none of {', '.join(ACCEL_SIGNS)} "
                         "(an edited file?): recalibrate, or write the --accel-sign it was fitted with")
    given = then_sign(read_sign(log), accel_sign) if log is not None else then_sign(None, accel_sign)
    if given == stored:
        return
    # the option that gives the fitted sign: a table's, which extract signed already, undoes extract's first
    want = then_sign(read_sign(log), stored) if log is not None else stored
    where = " (relative to the recording the table was extracted from)" if log is not None else ""
    # the other fix is the one the sign checks on the data name (``heading.conventions._sign_fix``): the sign given
    # here, and a calibration fitted with it
    typed = accel_sign or SPECIFIC_FORCE
    raise InputError(f"the calibration was fitted to readings whose accelerometer was read with --accel-sign {stored}, "
                     f"these are read as --accel-sign {given}{where}, which mirrors every tilt-compensated heading: "
                     f"pass --accel-sign {want}, or, where these readings need --accel-sign {typed} (a check of their "
                     f"dip or gravity said so), recalibrate with it and keep it here")


def _as_the_table(metadata: dict, prov: dict, given: dict[str, str]) -> str:
    """For a calibration fitted to a table extract wrote (by name: ``extracted_table``), the reading of CSV readings
    as that table or a copy of it (standard input has no sidecar): its own mapping (``input_axes``, relative to the
    table) is what they need then, not the log's, which would map the table twice. Empty otherwise."""
    table, axes = prov.get("extracted_table"), (metadata or {}).get("input_axes")
    if not table or not isinstance(axes, dict):
        return ""
    mag = str(axes.get("mag") or "frd")
    accel = str(axes.get("accel") or mag)
    same = _same_mapping(mag, given["mag"]) and _same_mapping(accel, given["accel"])
    return (f"the calibration was fitted to the table {table} extracted from that log: if these are that table or a "
            "copy of it (standard input has no sidecar), "
            + ("they are mapped as it was, nothing to change; " if same else
               f"pass --axes {_option(mag)} --accel-axes {_option(accel)} (as it was fitted); ")
            + "else ")


def _undo(stored: str, extracted_with: str | None) -> str:
    """The mapping of a table ``compasscal extract`` mapped with ``extracted_with`` that makes it the log mapped with
    ``stored``: ``stored`` after the inverse of ``extracted_with`` (an orthogonal matrix: its transpose)."""
    try:
        return describe_axes(parse_axes(stored, allow_left_handed=True)
                             @ parse_axes(extracted_with, allow_left_handed=True).T)
    except InputError:   # a spec the file holds that no longer parses: the stored one, as written
        return stored


def _option(spec: str) -> str:
    """``spec`` as an option takes it: a left-handed mapping (which a stored or composed spec writes without it)
    with its '!'."""
    try:
        mirrored = np.linalg.det(parse_axes(spec, allow_left_handed=True)) < 0
    except InputError:   # a spec the file holds that no longer parses: as written
        return spec
    return f"{spec}!" if mirrored and not spec.rstrip().endswith("!") else spec


def _relative_to_source(prov: dict, source: dict) -> bool:
    """Whether a calibration's stored mapping (provenance ``prov``) is relative to a recording's reader, as the
    source of an extracted table is read (``source``: the table's sidecar's metadata of it), rather than to a
    table's columns: fitted to a log (its reader's axes), to an extracted table by name (the provenance's mapping is
    its source's), or to the very CSV the table was extracted from (one fingerprint). A calibration fitted to a CSV
    otherwise (a table on standard input, a copy without its sidecar) or an older file's ``input_axes`` of an
    extracted table is relative to the table: re-basing it would advise mapping the table twice."""
    if "extracted_table" in prov:
        return isinstance(prov.get("axes"), dict)
    if _reading_kind(prov.get("source_format") or "csv") != "csv":
        return True
    fingerprint = prov.get("fingerprint")
    return isinstance(fingerprint, dict) and fingerprint == source.get("fingerprint")


def _reading_kind(source_format: object) -> str:
    """Formats whose readers give the same axes: a live text stream's lines are a CSV's columns, a live MAVLink
    stream's messages a tlog's (``io.tlog``, the one MAVLink reader)."""
    kind = str(source_format).rstrip("2")
    return {TEXT_STREAM_FORMAT: "csv", "mavlink": "tlog"}.get(kind, kind)


def _same_mapping(stored: str | None, given: str) -> bool:
    # the options were checked (a left-handed one needs its '!'); one composed with an extract mapping has none
    mapping = parse_axes(given, allow_left_handed=True)
    try:
        return bool(np.array_equal(parse_axes(stored or "frd", allow_left_handed=True), mapping))
    except InputError:   # a spec the file holds that no longer parses: compared as written
        return stored == given


__all__ = ["input_axes", "require_same_axes"]
