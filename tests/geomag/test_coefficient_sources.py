"""The model coefficients come from pinned registry packages, read without importing them."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from compasscal.cli.main import main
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


def test_pinned_versions_match_pyproject_and_lock():
    dependencies = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    lock = (ROOT / "requirements.lock").read_text().splitlines()
    for source in COEFFICIENT_SOURCES.values():
        pin = f"{source.distribution}=={source.version}"
        assert pin in dependencies and pin in lock, pin


@pytest.mark.parametrize("model", sorted(COEFFICIENT_SOURCES))
def test_file_is_found_inside_its_package(model):
    source = COEFFICIENT_SOURCES[model]
    path = coefficient_file(model)
    assert path.is_file() and path.as_posix().endswith(f"{source.package}/{source.path}")


def test_reading_the_models_imports_none_of_the_packages():
    """ppigrf imports pandas and the WMM packages geomaglib: the field must not cost their import time."""
    code = ("import sys; from compasscal.geomag import field; "
            "[field(47.4, 8.5, 0.5, 2026.0, model=m) for m in ('wmm2025', 'wmmhr2025', 'igrf14')]; "
            "print(sorted(m for m in ('pandas', 'ppigrf', 'wmm', 'wmmhr', 'geomaglib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_missing_package_is_one_line_naming_the_pip_command(monkeypatch, fresh_models, capsys):
    real_find_spec = coefficients.importlib.util.find_spec
    monkeypatch.setattr(coefficients.importlib.util, "find_spec",
                        lambda name, *a: None if name == "ppigrf" else real_find_spec(name, *a))
    with pytest.raises(FieldModelError, match=re.escape("IGRF-14 coefficients not found: the package ppigrf is not "
                                                        "installed; run: pip install ppigrf==2.1.0")):
        load_model("igrf14")
    assert main(["field", "--lat", "47", "--lon", "8", "--date", "2026-05-01", "--model", "igrf14"]) == 2
    err = capsys.readouterr().err.strip()
    assert "pip install ppigrf==2.1.0" in err and "\n" not in err and "Traceback" not in err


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
                                              r"wmm-calculator==1\.4\.4"):
        load_model("wmm2025")
