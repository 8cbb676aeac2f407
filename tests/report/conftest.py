"""Fixtures for the report tests: calibration runs (simulated and real) and a headless-Chromium page checker."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

from compasscal.pipeline import CalibrationRun, run_calibration
from compasscal.io.csv import read_csv
from compasscal.simulation import scenario, simulate
from _support.shared_data import shared_data, skip_or_fail

#: the report tests use every 8th sample of the QMC5883L log (2,844 of 22,745): the same coverage, 8x faster
TOMI_DECIMATION = 8
CHROMIUM = "/usr/bin/chromium"


# ------------------------------------------------------------------------------------------------ runs
@pytest.fixture(scope="session")
def paper_run() -> CalibrationRun:
    """The paper's compass (Table 1 offsets and scales, raw counts), full rotation with accelerometer."""
    return run_calibration(scenario("paper", n=2000, seed=3).recording)


@pytest.fixture(scope="session")
def ck_run() -> CalibrationRun:
    """Real recording (CK-Explorer, 12,000 samples, whole sphere, large hard iron), magnetometer-only fit."""
    return run_calibration(read_csv(shared_data("real/ckexplorer_acc_mag_log.csv")), use_accel=False)


@pytest.fixture(scope="session")
def tomi_run() -> CalibrationRun:
    """Real QMC5883L recording (strongly distorted, mag only, 50 Hz), decimated here at test time. Its dip is not
    measured (no accelerometer), so its prediction is judged at the assumed span's 75 deg, above the default limit
    (3.6 deg): the report of its fit is what these tests read, at a raised --max-heading-error."""
    rec = read_csv(shared_data("real/tomisuarez_qmc5883l_filtered_raw.csv"), units="counts")
    return run_calibration(rec.select(slice(None, None, TOMI_DECIMATION)), max_heading_error_deg=5.0)


def truth_run(sim) -> CalibrationRun:
    """A CalibrationRun with the simulation's true calibration (for recordings no fit may accept, e.g. a turn)."""
    cal = sim.truth.calibration()
    return CalibrationRun(calibration=cal, recording=sim.recording, fit=None)


@pytest.fixture(scope="session")
def turn_run() -> CalibrationRun:
    """A constant-rate level turn (two full turns, +-3 deg wobble) with the true calibration."""
    return truth_run(simulate(3000, motion="turn", noise_std=0.2, seed=7))


# ------------------------------------------------------------------------------------------------ browser
PROBE = """<script>
window.__errors = [];
window.addEventListener('error', function (e) {
  var t = e.target;
  if (t && t !== window && (t.src || t.href)) { __errors.push('resource failed: ' + (t.src || t.href).slice(0, 80)); }
  else { __errors.push('uncaught: ' + e.message); }
}, true);
window.addEventListener('unhandledrejection', function (e) { __errors.push('unhandled rejection: ' + e.reason); });
document.addEventListener('securitypolicyviolation', function (e) {
  __errors.push('CSP violation: ' + e.violatedDirective + ' ' + e.blockedURI);
});
var __ce = console.error;
console.error = function () { __errors.push('console.error: ' + Array.prototype.join.call(arguments, ' ')); };
window.addEventListener('load', function () {
  var imgs = document.images, broken = 0;
  for (var i = 0; i < imgs.length; i++) { if (!imgs[i].complete || imgs[i].naturalWidth === 0) broken++; }
  var d = document.createElement('pre');
  d.id = '__probe';
  d.setAttribute('data-images', imgs.length);
  d.setAttribute('data-broken', broken);
  d.textContent = JSON.stringify(__errors);
  document.body.appendChild(d);
});
</script>"""

#: a static page logs nothing to the console: any console line (INFO:CONSOLE, ERROR:CONSOLE, ...) is a failure,
#: e.g. "Uncaught ReferenceError", a CSP refusal or "Failed to load resource"
_CONSOLE_ERROR = re.compile(r":CONSOLE[:(\]]|Uncaught|Refused to (load|apply|execute|connect)|Failed to load resource|"
                            r"Content Security Policy", re.I)


@dataclass
class PageCheck:
    errors: list[str]
    images: int
    broken: int
    #: console lines of the unmodified page (screenshot run) and of the probe copy
    stderr_errors: list[str]
    page_console: list[str]
    screenshot: Path | None


class Browser:
    """Headless Chromium, fresh profile per call, no network services."""

    def __init__(self, exe: str, tmp: Path):
        self.exe = exe
        self.tmp = tmp
        self._n = 0

    def _run(self, url: str, *extra: str, timeout: float = 90) -> subprocess.CompletedProcess:
        self._n += 1
        profile = self.tmp / f"profile{self._n}"
        cmd = [self.exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--disable-extensions", "--disable-dev-shm-usage", f"--user-data-dir={profile}",
               "--enable-logging=stderr", "--v=0", *extra, url]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=dict(os.environ))

    def check(self, page: Path, *, screenshot: bool = True) -> PageCheck:
        """Load a copy of ``page`` with an error probe injected (``--dump-dom``) and, unmodified, take a
        screenshot while watching the console log on stderr."""
        page = Path(page).resolve()
        text = page.read_text(encoding="utf-8")
        # the page forbids scripts (CSP): allow only inline ones in the probe copy, leave every other rule as is
        probe_text = re.sub(r'(<meta http-equiv="Content-Security-Policy" content=")([^"]*)"',
                            lambda m: f"{m.group(1)}{m.group(2)}; script-src 'unsafe-inline'\"", text, count=1)
        probe_text = probe_text.replace("<head>", "<head>\n" + PROBE, 1)
        probe = page.with_name(".probe-" + page.name)
        probe.write_text(probe_text, encoding="utf-8")
        try:
            res = self._run(probe.as_uri(), "--dump-dom", "--virtual-time-budget=5000")
        finally:
            probe.unlink()
        m = re.search(r'<pre id="__probe" data-images="(\d+)" data-broken="(\d+)">(.*?)</pre>', res.stdout, re.S)
        if m is None:
            raise AssertionError(f"the error probe did not run (rc {res.returncode}); stderr tail:\n"
                                 + res.stderr[-2000:])
        import html as _html
        errors = json.loads(_html.unescape(m.group(3)))
        shot = None
        page_console: list[str] = []
        if screenshot:
            shot = self.tmp / f"shot{self._n}.png"
            res2 = self._run(page.as_uri(), f"--screenshot={shot}", "--window-size=1280,2000")
            if res2.returncode != 0 or not shot.exists():
                raise AssertionError(f"no screenshot (rc {res2.returncode}): {res2.stderr[-2000:]}")
            page_console = [ln for ln in res2.stderr.splitlines() if _CONSOLE_ERROR.search(ln)]
        stderr_errors = page_console + [ln for ln in res.stderr.splitlines() if _CONSOLE_ERROR.search(ln)]
        return PageCheck(errors=errors, images=int(m.group(1)), broken=int(m.group(2)),
                         stderr_errors=stderr_errors, page_console=page_console, screenshot=shot)


@pytest.fixture
def browser(tmp_path) -> Browser:
    exe = shutil.which("chromium") or (CHROMIUM if os.path.exists(CHROMIUM) else None)
    if exe is None:
        skip_or_fail("chromium not installed: run .ci/install-chromium.sh (apt-get install chromium)")
    return Browser(exe, tmp_path)
