"""A guard: package code reads the typed quality record by attribute, never by the file's key.

``CalibrationQuality`` / ``PredictedHeadingError`` keep ``get``, ``[]`` and ``in`` for users (code written against
the JSON document); inside ``compasscal`` a key read hides a renamed or mistyped figure from mypy and the reader.
``key_reads_in_package`` records every such read whose caller is a module of the package; the autouse fixture
``no_key_reads_of_the_quality_record`` (imported by tests/conftest.py) fails any test whose run made one.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

import compasscal
from compasscal.data import quality_record

PACKAGE = Path(compasscal.__file__).resolve().parent
RECORD_MODULE = Path(quality_record.__file__).resolve()
#: the record's own lookup (a block inside another records its reads alone: the outer guard does not see them)
_LOOKUP = quality_record._Record._lookup


def _package_caller() -> str | None:
    """'report/summary.py:42' for the first frame outside quality_record.py, when it is a package module."""
    frame = sys._getframe(2)
    while frame is not None and Path(frame.f_code.co_filename).resolve() == RECORD_MODULE:
        frame = frame.f_back
    if frame is None:
        return None
    path = Path(frame.f_code.co_filename).resolve()
    if PACKAGE not in path.parents:
        return None
    return f"compasscal/{path.relative_to(PACKAGE).as_posix()}:{frame.f_lineno}"


@contextlib.contextmanager
def key_reads_in_package() -> Iterator[list[str]]:
    """Within the block, every read of a quality record by key from package code, as 'module:line (key)'."""
    found: list[str] = []
    outer = quality_record._Record._lookup

    def lookup(self, key):
        where = _package_caller()
        if where is not None:
            found.append(f"{where} ({type(self).__name__} by key {key!r})")
        return _LOOKUP(self, key)

    quality_record._Record._lookup = lookup  # type: ignore[method-assign]
    try:
        yield found
    finally:
        quality_record._Record._lookup = outer  # type: ignore[method-assign]


@pytest.fixture(autouse=True)
def no_key_reads_of_the_quality_record():
    with key_reads_in_package() as found:
        yield
    if found:
        pytest.fail("package code read the quality record by key (read the attribute instead): "
                    + "; ".join(sorted(set(found))), pytrace=False)
