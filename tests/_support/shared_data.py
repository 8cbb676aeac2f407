"""Where the tests find third-party data: ../shared/data beside the checkout, never a copy in the repository.

Recordings, logs and the WMM test values were written by other projects; the repository commits none of them
(tests/test_no_third_party_copies.py checks). CI has ../shared beside its clone. In a clone without it the tests
that need a file skip with a one-line reason; with ``CI`` set in the environment they fail instead, so a CI run
never passes by skipping them.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
#: ../shared/data relative to the repository root (resolved, so messages show a real path)
SHARED_DATA = (REPO_ROOT / ".." / "shared" / "data").resolve()


def skip_or_fail(reason: str) -> None:
    """Skip the calling test with ``reason``, or fail it when ``CI`` is set (CI must have everything)."""
    if os.environ.get("CI"):
        pytest.fail(f"{reason} (CI is set, so this fails instead of skipping)", pytrace=False)
    pytest.skip(reason)


def shared_data(relative: str) -> Path:
    """Path of ``../shared/data/<relative>`` (e.g. ``"logs/px4_sample.ulg"``); skips the test when it is missing
    (fails when ``CI`` is set)."""
    path = SHARED_DATA / relative
    if not path.is_file():
        where = "../shared/data is absent" if not SHARED_DATA.is_dir() else f"not in {SHARED_DATA}"
        skip_or_fail(f"{relative} not found: {where}")
    return path
