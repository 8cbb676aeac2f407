"""--gyro-units deg/s on a recording without a gyro was accepted silently (it changes nothing): a warning says
so; ``python -m compasscal`` runs the command line (it failed: no compasscal/__main__.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.io import read_recording

NO_EFFECT = "--gyro-units deg/s given, but the recording has no gyro readings"


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    d = tmp_path_factory.mktemp("gyro_units")
    assert main(["simulate", "-n", "600", "--seed", "5", "-o", str(d / "sim.csv"), "-q"]) == 0
    table = np.genfromtxt(d / "sim.csv", delimiter=",", names=True)
    keep = [n for n in table.dtype.names if n not in ("gx", "gy", "gz")]
    np.savetxt(d / "nogyro.csv", np.column_stack([table[n] for n in keep]), delimiter=",", header=",".join(keep),
               comments="", fmt="%.12g")
    return d


def test_gyro_units_without_a_gyro_warns(tables, tmp_path):
    with pytest.warns(UserWarning, match=NO_EFFECT):
        assert main(["calibrate", str(tables / "nogyro.csv"), "--gyro-units", "deg/s",
                     "-o", str(tmp_path / "c.json")]) == 0
    with pytest.warns(UserWarning, match=NO_EFFECT):   # the streamed reader of apply too
        assert main(["apply", str(tmp_path / "c.json"), str(tables / "nogyro.csv"), "--gyro-units", "deg/s",
                     "-o", str(tmp_path / "a.csv")]) == 0


def test_gyro_units_with_a_gyro_or_by_default_do_not_warn(tables, recwarn):
    with_gyro = read_recording(tables / "sim.csv", gyro_units="deg/s")
    plain = read_recording(tables / "sim.csv")
    np.testing.assert_allclose(with_gyro.gyro_rad_s, np.radians(plain.gyro_rad_s))   # deg/s read as such
    read_recording(tables / "nogyro.csv")
    assert not [w for w in recwarn if "--gyro-units" in str(w.message)]


def test_python_dash_m_compasscal_runs_the_command_line(tmp_path):
    res = subprocess.run([sys.executable, "-m", "compasscal", "field", "--lat", "47", "--lon", "8", "--date",
                          "2026-01-01", "--json"], capture_output=True, timeout=120, cwd=tmp_path,
                         env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert res.returncode == 0, res.stderr
    assert b"declination" in res.stdout
    bad = subprocess.run([sys.executable, "-m", "compasscal", "nope"], capture_output=True, timeout=120,
                         cwd=tmp_path)
    assert bad.returncode == 2 and b"invalid choice" in bad.stderr and b"Traceback" not in bad.stderr
