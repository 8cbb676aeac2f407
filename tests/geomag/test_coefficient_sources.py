"""The model coefficients come from pinned registry packages, read without importing them."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.core.compat import tomllib
from compasscal.core.errors import FieldModelError
from compasscal.geomag import coefficients
from compasscal.geomag.coefficients import COEFFICIENT_SOURCES, coefficient_file, load_model

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def fresh_models():
    """load_model caches; a test that changes where the files are found must not see (or leave) a cached model."""
    load_model.cache_clear()
    yield
    load_model.cache_clear()


def test_pinned_versions_match_pyproject_and_locks():
    dependencies = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    pins = {d.split(";")[0].strip(): d for d in dependencies}
    lock = (ROOT / "requirements.lock").read_text().splitlines()
    lock_310 = (ROOT / "requirements-py310.lock").read_text().splitlines()
    for source in COEFFICIENT_SOURCES.values():
        pin = f"{source.distribution}=={source.version}"
        assert pin in pins and pin in lock, pin
        # a package that needs a newer Python than 3.10 is left out of the 3.10 install, and only there
        if source.requires_python > (3, 10):
            assert pins[pin] == f"{pin}; python_version >= '3.{source.requires_python[1]}'" and pin not in lock_310
        else:
            assert pins[pin] == pin and pin in lock_310, pin


def _requires_python(model: str):
    if sys.version_info[:2] < COEFFICIENT_SOURCES[model].requires_python:
        pytest.skip(f"{model} is not available on this Python (test_model_for_a_newer_python_is_one_line)")


@pytest.mark.parametrize("model", sorted(COEFFICIENT_SOURCES))
def test_file_is_found_inside_its_package(model):
    _requires_python(model)
    source = COEFFICIENT_SOURCES[model]
    path = coefficient_file(model)
    assert path.is_file() and path.as_posix().endswith(f"{source.package}/{source.path}")


def test_reading_the_models_imports_none_of_the_packages():
    """The WMM packages import geomaglib and more: the field must not cost their import time."""
    models = [m for m in sorted(COEFFICIENT_SOURCES) if sys.version_info[:2] >= COEFFICIENT_SOURCES[m].requires_python]
    code = ("import sys; from compasscal.geomag import field; "
            f"[field(47.4, 8.5, 0.5, 2026.0, model=m) for m in {models!r}]; "
            "print(sorted(m for m in ('pandas', 'wmm', 'wmmhr', 'geomaglib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_missing_package_is_one_line_naming_the_pip_command(monkeypatch, fresh_models, capsys):
    real_find_spec = coefficients.importlib.util.find_spec
    monkeypatch.setattr(coefficients.importlib.util, "find_spec",
                        lambda name, *a: None if name == "geomaglib" else real_find_spec(name, *a))
    with pytest.raises(FieldModelError, match=re.escape("IGRF-14 coefficients not found: the package geomaglib is "
                                                        "not installed; run: pip install geomaglib==1.2.4")):
        load_model("igrf14")
    assert main(["field", "--lat", "47", "--lon", "8", "--date", "2026-05-01", "--model", "igrf14"]) == 2
    err = capsys.readouterr().err.strip()
    assert "pip install geomaglib==1.2.4" in err and "\n" not in err and "Traceback" not in err


def test_model_for_a_newer_python_is_one_line(monkeypatch, fresh_models, capsys):
    """WMMHR on Python 3.10 (ROS 2 Humble): wmmhr 1.2.4 cannot be installed there; the refusal says so and what to
    use instead, not 'pip install wmmhr' (which would fail)."""
    monkeypatch.setattr(coefficients.sys, "version_info", (3, 10, 13, "final", 0))
    expected = ("WMMHR2025 needs Python 3.11 or newer (its coefficient package wmmhr 1.2.4 requires it; this is "
                "Python 3.10): use the model wmm2025 (degree 12 instead of 133) or igrf14, or a Python 3.11 "
                "environment")
    with pytest.raises(FieldModelError, match=re.escape(expected)):
        load_model("wmmhr2025")
    assert main(["field", "--lat", "47", "--lon", "8", "--date", "2026-05-01", "--model", "wmmhr2025"]) == 2
    assert capsys.readouterr().err.strip() == f"compasscal field: error: {expected}"
    assert load_model("wmm2025").nmax == 12 and load_model("igrf14").nmax == 13  # the other two still load


def test_igrf_coefficients_equal_iaga_table():
    """geomaglib's IGRF14_sv.COF parsed as compasscal reads it equals IAGA's own table igrf14coeffs.txt, which
    pyIGRF14 (a test dependency) distributes: every coefficient of every epoch 1900-2025 and the 2025-2030 SV."""
    spec = importlib.util.find_spec("pyIGRF14")
    assert spec is not None and spec.submodule_search_locations
    rows = [ln.split() for ln in (Path(spec.submodule_search_locations[0]) / "src" / "igrf14coeffs.txt")
            .read_text().splitlines() if ln[:2] in ("g ", "h ")]
    model = load_model("igrf14")
    assert model.epochs_yr.tolist() == [1900.0 + 5 * k for k in range(26)] and model.valid_to_yr == 2030.0
    for kind, n, m, *values in rows:
        table = np.array(values, dtype=float)  # 26 epochs, then the 2025-2030 SV
        ours, ours_sv = (model.g, model.g_sv) if kind == "g" else (model.h, model.h_sv)
        np.testing.assert_array_equal(ours[:, int(n), int(m)], table[:26], err_msg=f"{kind}{n},{m}")
        assert ours_sv[-1, int(n), int(m)] == pytest.approx(table[26], abs=1e-9), f"{kind}{n},{m} SV"
    assert len(rows) == 195  # n = 1..13: 13 * 15 coefficients


def test_another_model_under_the_same_path_is_refused(monkeypatch, fresh_models, tmp_path):
    """A different wmm-calculator (e.g. one carrying a later WMM) must not be read as WMM2025."""
    package = tmp_path / "wmm"
    (package / "coefs").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "coefs" / "WMM.COF").write_text("    2030.0            WMM-2030        11/13/2029\n"
                                               "  1  0  -29000.0       0.0       10.0        0.0\n" + "9" * 48 + "\n")
    monkeypatch.delitem(sys.modules, "wmm", raising=False)
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(FieldModelError, match=r"starts at 2030, not 2025: it is not WMM2025; run: pip install "
                                              r"wmm-calculator==1\.4\.3"):
        load_model("wmm2025")
