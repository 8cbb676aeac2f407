"""``flight --report`` opens with the verdict box calibrate's page has, and a refusal gets its own page."""

from __future__ import annotations

import re

from compasscal.cli.main import main
from _support.shared_data import shared_data


def _text(html: str) -> str:
    return " ".join(re.sub(r"<[^>]+>", " ", html).split())


def test_flight_page_has_the_verdict_box(tmp_path):
    log = shared_data("logs/dronekit_la_log171.bin")
    out, rep = tmp_path / "cals", tmp_path / "rep"
    assert main(["flight", str(log), "--instance", "all", "-o", str(out), "--report", str(rep)]) == 0
    html = (rep / "index.html").read_text()
    assert html.index('data-key="verdict"') < html.index("<nav>")
    box = _text(html[html.index('data-key="verdict"'):html.index("</div>", html.index('data-key="verdict"'))])
    assert "Accepted" in box and "Compass 1 (log instance, 0-based): accepted" in box
    assert "interference" in box and "offsets" in box and "predicted heading error" in box
    # the export commands name the files written and the firmware's 1-based slot
    assert f"compasscal export {out}/instance1.json --format ardupilot -o compass2.param" in box
    assert "--format px4" not in box                                       # a DataFlash log: ArduPilot only
    # compass 0 (COMPASS_ORIENT 38: no rotation can be composed with it) chose a rotation the export then refused;
    # the rotation is no candidate now and the best model the firmware takes (iron) predicts 2.06 deg, within the
    # default limit (2.81 and refused before the leverage-corrected jackknife). Every calibration written exports
    assert "Compass 0 (log instance, 0-based): accepted" in box
    assert "export refuses" not in box and "--instance all -o compasses.param" in box
    assert "trust compass 0 (lowest held-back residual)" in box
    # the compasses are compared against the firmware's pre-arm limits (compass 2 is calibrated since the crash's
    # last seconds are left out of its fit: 1.7 deg predicted, it was 3.5 and refused)
    assert "Compass 2 (log instance, 0-based): accepted" in box
    assert "compasses consistent (compasses 1 and 2)" in box and "60 deg (horizontal)" in box
    assert re.search(r"GPS course check: logged yaw minus GPS ground course .* median -8\d\.\d deg", box)
    # a compass above --max-heading-error (issue 20) is refused in the box, with the figure and the limit (compass
    # 0 predicts 2.06 deg, compass 1 1.95, compass 2 1.20)
    rep2 = tmp_path / "rep2"
    assert main(["flight", str(log), "--instance", "all", "-o", str(tmp_path / "cals2"), "--report", str(rep2),
                 "--max-heading-error", "1.5"]) == 0
    html = (rep2 / "index.html").read_text()
    box = _text(html[html.index('data-key="verdict"'):html.index("</div>", html.index('data-key="verdict"'))])
    assert "Compass 1: refused" in box and "&gt; 1.5 deg" in box and "raise --max-heading-error" in box
    assert "not candidates: rotation, rotation + interference" in box          # compass 0's refusal names them


def test_flight_refusal_writes_a_page(tmp_path):
    rep = tmp_path / "rep"
    # --model iron: a still log determines the offsets only (flight/still.py), so this is refused
    assert main(["flight", str(shared_data("logs/px4_sitl_tagged_params.ulg")), "-o", str(tmp_path / "c.json"),
                 "--model", "iron", "--report", str(rep)]) == 3
    html = (rep / "index.html").read_text()
    assert 'data-value="refused"' in html and "barely turned" in html
    assert not (tmp_path / "c.json").exists()
