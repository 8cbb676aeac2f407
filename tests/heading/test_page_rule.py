"""The heading page's verdict rule (issue 21 item 4): "Refused" from REFUSED_DISTURBED_SHARE of disturbed samples on,
stated on the page and in docs/recording.md as a rule, not a measured threshold."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from compasscal.heading.table import REFUSED_DISTURBED_SHARE, compute_heading
from compasscal.simulation import simulate

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def heading_case():
    sim = simulate(400, motion="tilt", noise_std=0.05, accel_noise_mps2=0.005, seed=5)
    return sim.recording, sim.truth.calibration()


def _verdict(table, rec, cal, directory) -> str:
    pytest.importorskip("matplotlib")  # the 'report' extra
    from compasscal.report import write_heading_report

    html = write_heading_report(table, rec, cal, directory).read_text(encoding="utf-8")
    assert "refused when 50 % or more of the samples are disturbed (a stated rule, not a measured threshold" in html
    return re.search(r'data-key="verdict" data-value="(\w+)"', html).group(1)


@pytest.mark.parametrize("disturbed,verdict", [(0, "accepted"), (199, "accepted"), (200, "refused"),
                                               (400, "refused")])
def test_refused_from_half_of_the_samples_disturbed(heading_case, tmp_path, disturbed, verdict):
    rec, cal = heading_case
    table = compute_heading(rec, cal)
    assert not table.disturbed.any()  # the simulated truth calibrates every sample into the field
    mask = np.zeros(len(table), dtype=bool)
    mask[:disturbed] = True
    assert REFUSED_DISTURBED_SHARE == 0.5
    assert _verdict(dataclasses.replace(table, disturbed=mask), rec, cal, tmp_path / "page") == verdict


def test_the_rule_is_documented_with_its_measurement():
    text = (ROOT / "docs" / "recording.md").read_text(encoding="utf-8")
    assert '"Refused" when 50 % or more of its samples are disturbed' in text
    assert "stated rule, not a measured threshold" in text and "benchmarks/heading_disturbed.py" in text
    assert (ROOT / "benchmarks" / "heading_disturbed.py").is_file()
