"""The package's annotations hold: mypy (configured in pyproject.toml, pinned in the test extra) finds no error in
``compasscal``, and what a numpy user reaches for is typed, not ``Any`` (CI runs pytest only, so it runs here)."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

from _support.shared_data import skip_or_fail


ROOT = Path(__file__).resolve().parents[1]

PROBE = '''
import numpy as np
import compasscal
from compasscal import Calibration

def probe(cal: Calibration, mag: np.ndarray) -> None:
    reveal_type(cal.offset)
    reveal_type(cal.matrix)
    reveal_type(cal.quality.field_scatter_pct)
    reveal_type(cal.quality.prediction.level)
    reveal_type(cal.heading(mag).heading_mag_deg)
    reveal_type(compasscal.calibrate(mag))
'''


def test_mypy_passes_on_the_package_and_the_api_is_typed(tmp_path):
    if importlib.util.find_spec("mypy") is None:
        msg = "mypy not installed (pip install -e '.[test]')"
        skip_or_fail(msg + ": the type check is part of CI")
    probe = tmp_path / "probe.py"
    probe.write_text(PROBE)
    res = subprocess.run([sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
                          "--cache-dir", str(ROOT / ".mypy_cache"), str(ROOT / "compasscal"), str(probe)],
                         cwd=ROOT, capture_output=True, text=True, timeout=1200)
    out = res.stdout + res.stderr
    errors = [line for line in out.splitlines() if ": error:" in line]
    assert not errors, "\n".join(errors[:50])
    revealed = re.findall(r'Revealed type is "([^"]+)"', out)
    assert len(revealed) == 6, out[-2000:]
    offset, matrix, scatter, level, heading, calibration = revealed
    for array in (offset, matrix, heading):
        assert "ndarray" in array and "float64" in array and "Any" not in array.split("dtype[")[-1], array
    assert scatter == level == "float | None"
    assert calibration == "compasscal.data.calibration.Calibration"


def test_mypy_is_pinned_in_the_test_extra_and_locked_at_that_version():
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    pins = dict(d.split("==") for d in project["project"]["optional-dependencies"]["test"] if "==" in d)
    locked = dict(ln.split("==") for ln in (ROOT / "requirements.lock").read_text().splitlines()
                  if "==" in ln and not ln.startswith("#"))
    assert "mypy" in pins and locked.get("mypy") == pins["mypy"]
    config = project["tool"]["mypy"]
    # honest: no blanket switch-off; only third-party packages without type information are ignored
    assert not config.get("ignore_errors") and not config.get("ignore_missing_imports")
    for override in project["tool"]["mypy"].get("overrides", []):
        assert set(override) == {"module", "ignore_missing_imports"}
        assert not any(m.startswith("compasscal") for m in override["module"])
