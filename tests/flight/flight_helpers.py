"""Shared helpers of the in-flight calibration tests: the real logs (read from ../shared/data/logs) and fits of
simulated flights (cached: each takes about a second)."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import pytest

from compasscal.flight.fit import fit_flight, prepare_samples
from compasscal.flight.simulation import simulate_flight

LOGS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "logs"


def real_log(name: str) -> Path:
    """Path of a real log; skipped when absent, a failure when CI is set."""
    path = LOGS / name
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"{path} is missing (CI must have ../shared/data)")
        pytest.skip(f"{name} not in ../shared/data/logs; this test fails instead when CI is set")
    return path


@functools.lru_cache(maxsize=None)
def simulated_fit(seed: int, **kwargs):
    log, truth = simulate_flight(seed=seed, **kwargs)
    return log, truth, fit_flight(prepare_samples(log, 0))
