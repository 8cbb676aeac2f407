"""A local in-process Dask cluster of two single-threaded workers, one per test module."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def client():
    pytest.importorskip("distributed")
    from compasscal.fleet import open_client

    c = open_client(workers=2, processes=False)
    yield c
    c.close()
    c.cluster.close()
