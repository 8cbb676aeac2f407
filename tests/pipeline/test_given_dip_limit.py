"""A given dip near a magnetic pole is refused (heading is undefined there: review L3), from calibrate, fleet and
the API alike, naming the option as each caller spells it; a dip just inside the limit is accepted."""

from __future__ import annotations

import math

import numpy as np
import pytest

import compasscal
from compasscal.cli.main import main
from compasscal.core.errors import InputError
from compasscal.pipeline.assumed_dip import MAX_GIVEN_DIP_DEG, check_given_dip


def test_the_limit_is_where_the_horizontal_field_falls_below_6000_nt():
    assert 60000.0 * math.cos(math.radians(MAX_GIVEN_DIP_DEG)) == pytest.approx(6000.0)
    assert check_given_dip(-84.0) == 84.0
    for bad in (84.5, 89.0, 90.0, -90.0):
        with pytest.raises(InputError, match="magnetic pole"):
            check_given_dip(bad)


def test_calibrate_and_the_api_refuse_a_pole_dip(tmp_path, capsys):
    path = tmp_path / "mag.csv"
    np.savetxt(path, np.random.default_rng(0).normal(size=(50, 3)), delimiter=",", header="mx,my,mz", comments="")
    assert main(["calibrate", str(path), "--units", "uT", "--dip-deg", "90", "-o", str(tmp_path / "c.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--dip-deg 90" in err[0] and "magnetic pole" in err[0], err
    assert not (tmp_path / "c.json").exists()
    with pytest.raises(InputError, match=r"dip_deg=89.*magnetic pole"):
        compasscal.calibrate(np.ones((50, 3)), units="uT", dip_deg=89.0)
