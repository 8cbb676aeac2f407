"""Packaging: the licence, the typing marker, the extras and the one-line error for a missing extra."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from _support.shared_data import shared_data

from compasscal.core.compat import tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_licence_and_typing_marker():
    text = (ROOT / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text and "END OF TERMS AND CONDITIONS" in text
    assert (ROOT / "compasscal" / "py.typed").is_file()
    assert '"py.typed"' in (ROOT / "pyproject.toml").read_text()


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _lock(name: str) -> dict[str, str]:
    return {ln.split("==")[0].lower(): ln.split("==")[1] for ln in (ROOT / name).read_text().splitlines()
            if "==" in ln and not ln.startswith("#")}


def test_python_310_is_supported_without_wmmhr():
    """issue 21: ROS 2 Humble runs Python 3.10. The package installs there (wmmhr, which needs 3.11, is left out by
    a marker, tomli stands in for tomllib), the 3.10 lock holds versions that support 3.10, and CI runs the core
    tests on it (.ci/run, when a python3.10 is on the machine)."""
    project = _project()
    assert project["requires-python"] == ">=3.10"
    deps = project["dependencies"]
    assert "wmmhr==1.2.4; python_version >= '3.11'" in deps and "tomli>=2.0; python_version < '3.11'" in deps
    lock = _lock("requirements-py310.lock")
    assert "wmmhr" not in lock and "tomli" in lock
    # numpy 2.2 and scipy 1.15 are the last minor versions that install on 3.10
    assert lock["numpy"].startswith("2.2.") and lock["scipy"].startswith("1.15.")
    docs = (ROOT / "docs" / "index.md").read_text()
    assert "Python 3.10 or newer" in docs and "WMMHR" in docs
    ci = (ROOT / ".ci" / "run").read_text()
    assert "requirements-py310.lock" in ci and "Python 3.10 step skipped" in ci
    subset = (ROOT / ".ci" / "py310-tests").read_text().split()
    assert all((ROOT / t).exists() for t in subset) and "tests/core" in subset
    # what needs a browser, a C compiler, a server or a cluster stays with the 3.11 run (CI's 90 minutes)
    assert not {"tests/report", "tests/live", "tests/fleet", "tests/runtime", "tests/test_docs.py"} & set(subset)


def test_compat_strenum_behaves_as_the_standard_one():
    from compasscal.core.compat import StrEnum
    from compasscal.data.calibration import Model

    class Colour(StrEnum):
        RED = "red"

    assert str(Colour.RED) == "red" and f"{Colour.RED}" == "red" and Colour.RED == "red"
    assert json.dumps({"model": Model("full")}) == '{"model": "full"}' and Model("full") == "full"


def test_core_dependencies_and_extras():
    project = _project()
    core = {d.split(">")[0].split("=")[0].split(";")[0].strip() for d in project["dependencies"]}
    # numerics and the geomagnetic model coefficients compasscal ships no copy of (compasscal/geomag/NOTICE);
    # ppigrf (which brought pandas, 85 MB) is gone: geomaglib carries IGRF-14; pyarrow (170 MB) is the 'fast' extra
    assert core == {"numpy", "scipy", "wmm-calculator", "geomaglib", "wmmhr", "tomli"}
    extras = project["optional-dependencies"]
    assert {d.split(">")[0] for d in extras["fast"]} == {"pyarrow"}
    assert {d.split(">")[0] for d in extras["logs"]} == {"pyulog", "pymavlink", "rosbags"}
    assert {d.split(">")[0] for d in extras["report"]} == {"matplotlib"}
    assert {d.split(">")[0] for d in extras["live"]} == {"starlette", "uvicorn[standard]", "pyserial"}
    assert {d.split(">")[0] for d in extras["fleet"]} == {"dask", "distributed", "pyarrow", "fsspec", "bokeh"}
    assert extras["all"] == ["compasscal[logs,report,live,fleet,fast]"]
    # requirements.lock (README commands 1 and 2) still holds every extra
    lock = _lock("requirements.lock")
    assert {"pyulog", "pymavlink", "rosbags", "matplotlib", "numpy", "scipy", "starlette", "uvicorn", "pyserial",
            "dask", "distributed", "pyarrow", "geomaglib", "wmmhr"} <= set(lock) and "ppigrf" not in lock
    # the docs extra is pinned, and locked at the same versions (CI builds the site with them: tests/test_docs.py)
    docs = dict(d.split("==") for d in extras["docs"])
    assert set(docs) == {"mkdocs", "mkdocs-material", "mkdocstrings", "mkdocstrings-python"}
    assert all(lock.get(name) == version for name, version in docs.items()), (docs, lock)


def test_core_install_size_is_stated():
    docs = (ROOT / "docs" / "index.md").read_text()
    assert "about 230 MB" in docs and "No pandas, no pyarrow" in docs


def test_without_pyarrow_apply_and_calibrate_give_the_same_numbers(monkeypatch, tmp_path):
    """The core install has no pyarrow: a CSV is read by the whole-file reader and written by Python, to the same
    values (pyarrow's spelling of a number may differ: 0.00001 against 1e-05)."""
    import numpy as np

    from compasscal.cli.main import main

    assert main(["simulate", "--scenario", "sphere", "-o", str(tmp_path / "rec.csv")]) == 0
    assert main(["calibrate", str(tmp_path / "rec.csv"), "-o", str(tmp_path / "cal.json"), "-q"]) == 0
    assert main(["apply", str(tmp_path / "cal.json"), str(tmp_path / "rec.csv"), "-o", str(tmp_path / "a.csv")]) == 0
    for name in ("pyarrow", "pyarrow.csv"):
        monkeypatch.setitem(sys.modules, name, None)
    assert main(["calibrate", str(tmp_path / "rec.csv"), "-o", str(tmp_path / "cal2.json"), "-q"]) == 0
    assert json.loads((tmp_path / "cal.json").read_text())["offset"] == \
        json.loads((tmp_path / "cal2.json").read_text())["offset"]
    assert main(["apply", str(tmp_path / "cal.json"), str(tmp_path / "rec.csv"), "-o", str(tmp_path / "b.csv")]) == 0
    a, b = (np.genfromtxt(tmp_path / f, delimiter=",", names=True) for f in ("a.csv", "b.csv"))
    assert a.dtype.names == b.dtype.names and len(a) == len(b) >= 1000
    for column in a.dtype.names:
        np.testing.assert_array_equal(a[column], b[column], err_msg=column)


def test_missing_extra_is_one_line_naming_the_pip_command(monkeypatch, capsys):
    from compasscal.cli.main import main

    monkeypatch.setitem(sys.modules, "pyulog", None)  # as if the 'logs' extra were not installed
    log = shared_data("logs/px4_sample.ulg")
    assert main(["calibrate", str(log)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["compasscal calibrate: error: this needs pyulog, which is not installed: "
                   "pip install 'compasscal[logs]' (or 'compasscal[all]')"]
