"""What Python 3.11 added that compasscal uses, for Python 3.10 (ROS 2 Humble's Python).

``StrEnum``: ``enum.StrEnum`` from 3.11 on; on 3.10 the same behaviour from ``str`` and ``Enum``: a member is its
value as a string, in ``str()``, in f-strings and in JSON, and compares equal to it.
``tomllib``: the standard library's from 3.11 on; on 3.10 the ``tomli`` package it was made from (a dependency
there, pyproject.toml).
"""

from __future__ import annotations

import enum
import sys

if sys.version_info >= (3, 11):
    import tomllib
    from enum import StrEnum
else:  # pragma: no cover (exercised by the Python 3.10 step of .ci/run)
    class StrEnum(str, enum.Enum):
        """``enum.StrEnum`` of Python 3.11: members are strings, ``str(member)`` is the value."""

        def __str__(self) -> str:
            return str.__str__(self)

        def __format__(self, spec: str) -> str:
            return str.__format__(str(self), spec)

        @staticmethod
        def _generate_next_value_(name: str, start: int, count: int, last_values: list) -> str:
            return name.lower()

    import tomli as tomllib

__all__ = ["StrEnum", "tomllib"]
