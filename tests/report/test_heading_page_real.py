"""``compasscal heading --report`` on a correct indoor BROAD recording at its site: the command accepts it with
nearly every sample flagged disturbed (the lab's field reads ~0.87 of IGRF's, the dip agrees), and the page it
writes agrees: accepted, the same share, the same statement of what it means (was: "Refused" from 50 % on).

broad_01 (undisturbed slow rotation; hand-held IMU, FLU axes, uT; Berlin 52.51 N 13.32 E, 2021-06-01), with the
calibration of broad_03 (the same IMU: calibrate refused broad_01 itself at the former default 2.5 deg).
"""

from __future__ import annotations

import html
import re

import pytest
from _support.shared_data import shared_data

from compasscal.cli.main import main

SITE = ["--lat", "52.51", "--lon", "13.32", "--date", "2021-06-01"]


def test_heading_and_its_page_agree_on_broad_01_at_its_site(tmp_path, capsys):
    pytest.importorskip("matplotlib")  # the 'report' extra
    b01 = shared_data("real/broad/broad_01_undisturbed_slow_rotation_A.csv")
    b03 = shared_data("real/broad/broad_03_undisturbed_slow_rotation_C.csv")
    cal = tmp_path / "b03.json"
    assert main(["calibrate", str(b03), "--axes", "flu", "--units", "uT", "-o", str(cal), "--no-report"]) == 0
    capsys.readouterr()
    assert main(["heading", "--cal", str(cal), str(b01), "--axes", "flu", "--units", "uT", *SITE,
                 "--report", str(tmp_path / "rep")]) == 0
    printed = capsys.readouterr().out
    share = float(re.search(r"disturbed samples \(.*\): \d+ \(([\d.]+) %\)", printed).group(1))
    meaning = re.search(r"^disturbed share: (.*)$", printed, re.M).group(1)
    assert share > 50.0   # the correct recording the old page rule called "Refused"
    assert "The field reads 0.8" in meaning and "while the median dip agrees" in meaning
    page = (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")
    assert re.search(r'data-key="verdict" data-value="(\w+)"', page).group(1) == "accepted"
    assert "Refused" not in page
    assert f"{share:.1f} % disturbed" in page
    box = html.unescape(page[page.index('data-key="verdict"'):page.index("<nav>")])
    assert meaning in box
