import numpy as np
import pytest

# autouse, every test: package code reads the typed quality record by attribute, never by file key (issue 19)
from _support.quality_keys import no_key_reads_of_the_quality_record  # noqa: F401


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
