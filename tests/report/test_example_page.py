"""The example's page: the verdict names the limit it was judged against, and the heading offset is explained."""

from __future__ import annotations

import re

from compasscal.cli.main import main


def test_example_verdict_states_its_limit_and_the_declination(tmp_path):
    rep = tmp_path / "rep"
    assert main(["calibrate", "--example", "--report", str(rep), "-o", str(tmp_path / "c.json")]) == 0
    html = (rep / "index.html").read_text()
    headline = re.search(r'data-key="verdict_headline">([^<]*)<', html).group(1)
    assert "judged against --max-heading-error 3 deg on the whole predicted figure" in headline
    assert "export" in html[html.index('data-key="next_steps"'):]
    note = re.search(r'data-key="offset_is_declination">([^<]*)<', html).group(1)
    assert "is the declination" in note and "-8.65 deg" in note
