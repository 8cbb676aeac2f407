"""The heading page's verdict agrees with ``compasscal heading`` (issue 21 item 4, then the closing note of stop 35):
the command does not refuse on the share of disturbed samples, so the page it writes does not headline "Refused"
on it either; the share is stated with what it means, on the page and in the summary alike, and in
docs/recording.md with its measurement."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from compasscal.heading.table import DISTURBED_MEANING, compute_heading
from compasscal.simulation import simulate

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def heading_case():
    sim = simulate(400, motion="tilt", noise_std=0.05, accel_noise_mps2=0.005, seed=5)
    return sim.recording, sim.truth.calibration()


def _page(table, rec, cal, directory) -> str:
    pytest.importorskip("matplotlib")  # the 'report' extra
    from compasscal.report import write_heading_report

    return write_heading_report(table, rec, cal, directory).read_text(encoding="utf-8")


@pytest.mark.parametrize("disturbed", [0, 199, 200, 400])
def test_the_page_is_accepted_at_any_disturbed_share_and_states_it(heading_case, tmp_path, disturbed):
    rec, cal = heading_case
    table = compute_heading(rec, cal)
    assert not table.disturbed.any()  # the simulated truth calibrates every sample into the field
    mask = np.zeros(len(table), dtype=bool)
    mask[:disturbed] = True
    marked = dataclasses.replace(table, disturbed=mask)
    html = _page(marked, rec, cal, tmp_path / "page")
    assert re.search(r'data-key="verdict" data-value="(\w+)"', html).group(1) == "accepted"
    assert "Refused" not in html and "refused when" not in html
    box = html[html.index('data-key="verdict"'):html.index("<nav>")]
    assert f"{100 * disturbed / len(table):.1f} % disturbed" in box
    meaning = marked.disturbed_meaning()
    if disturbed:
        assert meaning is not None and meaning.startswith(f"{100 * disturbed / len(table):.1f} % of the samples")
        assert "the share is stated, not judged" in box
        # the summary the command prints says the same
        assert f"disturbed share: {meaning}" in marked.summary_lines()
    else:
        assert meaning is None and "stated, not judged" not in box


def test_the_meaning_names_the_check_that_flags_and_a_site_field_that_differs(heading_case):
    rec, cal = heading_case
    # a calibration whose field strength is 10 % above the data's, at the simulated site: every |b| reads 0.909 of
    # the expected (no site: the calibration's field strength is the reference), the dip is the right one
    scaled = dataclasses.replace(cal, field_strength=cal.field_strength * 1.1)
    table = compute_heading(rec, scaled)
    assert table.disturbed_fraction == 1.0
    meaning = table.disturbed_meaning()
    assert "flagged by the field check in 100.0 % (median ratio 0.909)" in meaning
    assert "by the dip check in 0.0 %" in meaning and DISTURBED_MEANING in meaning
    # the site's field is not in play without a model: nothing said about it
    assert "of the model's" not in meaning


def test_the_statement_is_documented_with_its_measurement():
    text = " ".join((ROOT / "docs" / "recording.md").read_text(encoding="utf-8").split())
    assert "states the share of disturbed samples and does not call a run" in text
    assert "benchmarks/heading_disturbed.py" in text and '"Refused" when 50 %' not in text
    assert (ROOT / "benchmarks" / "heading_disturbed.py").is_file()
