"""The live page in headless Chromium (Playwright, the system's chromium): coverage grows during a replay, the
verdict reaches "good", the Save button writes a file Calibration.load accepts, the view turns with the mouse, and
the console stays clean.

Needs the Debian package ``chromium`` (.ci/install-chromium.sh): without it the test skips, or fails when CI is set.
"""

from __future__ import annotations

import functools

import os
import re
import shutil
import time

import pytest

from compasscal.data.calibration import Calibration
from compasscal.export import ExportOptions, export_calibration
from compasscal.simulation import simulate

from _support.live_server import TOKEN, serve
from _support.shared_data import skip_or_fail

CHROMIUM = "/usr/bin/chromium"


@pytest.fixture
def chromium() -> str:
    exe = CHROMIUM if os.path.exists(CHROMIUM) else shutil.which("chromium")
    if exe is None:
        skip_or_fail("chromium not installed: run .ci/install-chromium.sh (apt-get install chromium)")
    return exe


def _number(text: str) -> float | None:
    m = re.match(r"\s*([0-9.]+)", text)
    return float(m.group(1)) if m else None


def test_page_fills_reaches_good_and_saves(chromium, replay_factory, tmp_path):
    from playwright.sync_api import expect, sync_playwright

    out = tmp_path / "live-cal.json"
    rec = simulate(1500, motion="sphere", noise_std=0.3, seed=21).recording  # 120 s of turning
    # the simulated non-orthogonality leaves a 0.8 deg rotation in W: exported as PX4's custom rotation (the
    # default, nearest enum entry, would be refused as costing more than 1 deg of heading)
    exporter = functools.partial(export_calibration, options=ExportOptions(rotation="custom"))
    session = replay_factory(rec, 40.0, output=str(out), exporter=exporter)  # 3 s
    problems: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, headless=True,
                                    args=["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"])
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}")
                if m.type in ("error", "warning") else None)
        page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
        page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url}"))
        for served in serve(session):  # the replay starts once the browser is up
            try:
                page.goto(f"{served.url}/?token={TOKEN}")
                coverage: list[float] = []
                deadline = time.monotonic() + 20
                while time.monotonic() < deadline:
                    value = _number(page.text_content("#coverage") or "")
                    if value is not None:
                        coverage.append(value)
                    if page.get_attribute("#verdict", "data-state") == "good" and session.source.finished \
                            and session.view.n_fitted == session.stream.n:
                        page.wait_for_timeout(300)  # that refit has reached the page
                        coverage.append(_number(page.text_content("#coverage") or ""))
                        break
                    page.wait_for_timeout(150)
                assert page.get_attribute("#verdict", "data-state") == "good", page.text_content("#verdict")
                assert page.text_content("#verdict").startswith(("good: save (", "accepted: save"))
                assert len(coverage) >= 5 and coverage[0] < coverage[-1] and coverage[-1] >= 90, coverage
                assert page.evaluate("window.compasscalLive.updates()") >= 10
                # the 3-D view turns with the mouse
                page.wait_for_timeout(600)  # the last kept points have arrived
                canvas = page.locator("#view3d")
                before = canvas.screenshot()
                box = canvas.bounding_box()
                page.mouse.move(box["x"] + 200, box["y"] + 200)
                page.mouse.down()
                page.mouse.move(box["x"] + 350, box["y"] + 260, steps=8)
                page.mouse.up()
                page.wait_for_timeout(100)
                assert canvas.screenshot() != before
                page.screenshot(path=str(tmp_path / "live.png"))
                # save
                assert page.is_enabled("#save")
                page.click("#save")
                expect(page.locator("#message")).to_contain_text("saved to", timeout=5000)
                assert str(out) in page.text_content("#message")
                page.click("#export-px4")
                expect(page.locator("#message")).to_contain_text("px4 written to", timeout=5000)
                assert "CAL_MAG0_XOFF" in out.with_suffix(".params").read_text()
            finally:
                browser.close()
    cal = Calibration.load(out)
    assert cal.model == "full-accel" and cal.quality["predicted_heading_error_deg"]["tilt30"] < 1.0
    assert problems == [], problems
