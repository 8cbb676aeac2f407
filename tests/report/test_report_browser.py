"""The report opens in headless Chromium without console errors, all images decode, and a screenshot is taken.

Needs the Debian package ``chromium`` (.ci/install-chromium.sh). Without it the tests skip -- or fail when CI is set.
"""

from compasscal.report import Section, write_calibration_report, write_page

from _support.report_pages import png_stats


def test_report_opens_in_chromium(browser, paper_run, tmp_path):
    page = write_calibration_report(paper_run, tmp_path / "rep")
    check = browser.check(page)
    assert check.errors == [], check.errors
    assert check.stderr_errors == [], check.stderr_errors
    assert check.images == 6 and check.broken == 0
    size, std = png_stats(check.screenshot)
    assert size == (1280, 2000)
    assert std > 10, "the screenshot looks blank"


def test_real_report_opens_in_chromium(browser, tomi_run, tmp_path):
    page = write_calibration_report(tomi_run, tmp_path / "rep")
    check = browser.check(page, screenshot=False)
    assert check.errors == [] and check.stderr_errors == []
    # mag only, no turn, no reference: Fig. 6 does not apply and is left out
    assert check.images == 5 and check.broken == 0


def test_checker_catches_a_javascript_error(browser, tmp_path):
    page = write_page(tmp_path / "bad", "bad page",
                      [Section("boom", "<p>x</p><script>undefinedFunctionForTheTest();</script>")])
    check = browser.check(page)
    assert any("undefinedFunctionForTheTest" in e for e in check.errors), check.errors
    # the page's own policy forbids scripts: unmodified, Chromium refuses to run it and says so on the console
    assert any("Content Security Policy" in ln for ln in check.page_console), check.page_console


def test_checker_catches_a_remote_or_broken_resource(browser, tmp_path):
    page = write_page(tmp_path / "remote", "remote page",
                      [Section("net", '<img src="https://example.invalid/x.png" alt="remote">'
                                      '<img src="data:image/png;base64,AAAA" alt="broken">')])
    check = browser.check(page, screenshot=False)
    assert any("CSP violation" in e and "img-src" in e for e in check.errors), check.errors
    assert check.broken == 2
