"""What a test needs of the Python it runs on (.ci/run also runs the core tests on Python 3.10)."""

from __future__ import annotations

import sys

import pytest

#: WMMHR2025's coefficients come from wmmhr 1.2.4, which needs Python 3.11 (pyproject.toml leaves it out on 3.10);
#: there the model is refused in one line (tests/geomag/test_coefficient_sources.py checks that line)
needs_wmmhr = pytest.mark.skipif(sys.version_info < (3, 11), reason="WMMHR2025 needs Python 3.11 (wmmhr 1.2.4)")

WMMHR = pytest.param("wmmhr2025", marks=needs_wmmhr)
