"""Exceptions raised by the compasscal API.

Every user mistake (bad file, bad option, data that cannot support the requested fit) is one of these, with a
message that names the problem and the fix. The CLI turns them into a one-line message and an exit code.
"""

from __future__ import annotations


class CompassCalError(Exception):
    """Base class of every error compasscal raises on purpose."""

    exit_code = 2


class InputError(CompassCalError):
    """The input cannot be used as given: unreadable file, unknown column or unit, too few valid rows."""


class LogFormatError(InputError):
    """A log file is corrupt, truncated, of the wrong type or holds no magnetometer data."""


class CalibrationFileError(InputError):
    """A calibration file is of another format, misses keys or holds impossible values."""


class FieldModelError(CompassCalError):
    """The geomagnetic model cannot answer: date outside its validity window, altitude out of range."""


class FitRefused(CompassCalError):
    """The data do not support the requested calibration (coverage, degenerate fit, predicted heading error)."""

    exit_code = 3


class ExportError(CompassCalError):
    """The calibration cannot be expressed in the requested output format as asked (e.g. missing unit scale)."""
