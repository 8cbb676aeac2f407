"""Too few usable samples is one refusal in every command: exit 3 (the data cannot support the fit; the input was
readable), worded "only N usable samples ...; <what> needs at least M: <fix>"."""

from __future__ import annotations

import re

import numpy as np
import pytest

from compasscal.cli.main import main

N = 6


@pytest.fixture()
def short_turn(tmp_path):
    """6 samples of a level turn with attitude and position: readable by calibrate, vehicle and flight."""
    rng = np.random.default_rng(3)
    yaw = np.linspace(0.0, 2 * np.pi, N, endpoint=False)
    rows = ["t,mx,my,mz,ax,ay,az,roll,pitch,yaw,lat,lon,alt_m"]
    for i, a in enumerate(yaw):
        m = np.array([20 * np.cos(a), -20 * np.sin(a), 40.0]) + rng.normal(0, 0.1, 3)
        rows.append(f"{i * 0.1},{m[0]},{m[1]},{m[2]},0,0,-9.81,0,0,{np.degrees(a)},47.4,8.5,400")
    path = tmp_path / "short.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize("argv, minimum", [
    (["calibrate", "{rec}", "--units", "uT"], 9),
    (["vehicle", "--turn", "{rec}", "--method", "turn-only", "--units", "uT", "--lat", "47.4", "--lon", "8.5",
      "--date", "2025-06-01"], 50),
    (["flight", "{rec}", "--date", "2025-06-01", "--units", "uT"], 20),
])
def test_too_few_samples_is_one_refusal(short_turn, tmp_path, capsys, argv, minimum):
    out = tmp_path / "c.json"
    capsys.readouterr()
    code = main([a.format(rec=short_turn) for a in argv] + ["-o", str(out)])
    err = capsys.readouterr().err
    assert code == 3, err
    assert re.search(rf"only {N} usable samples.*; .* needs at least {minimum}( \([^)]*\))?: ", err), err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
