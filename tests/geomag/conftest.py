"""Shared helpers for the geomag tests: the official reference tables, read from ../shared/data/wmm (their `#`
headers name the sources; the repository keeps no copy)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from _support.shared_data import shared_data


def read_table(name: str) -> dict[str, np.ndarray]:
    """CSV with ``#`` comment lines (attribution) then a header row; 'NaN' cells become NaN."""
    with open(shared_data(f"wmm/{name}"), newline="") as handle:
        rows = list(csv.DictReader(line for line in handle if not line.startswith("#")))
    return {key: np.array([float(row[key]) for row in rows]) for key in rows[0]}


@pytest.fixture(scope="session")
def table():
    return read_table
