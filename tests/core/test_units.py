"""A wrong --units is named from the fitted field strength, not from |raw| (which a large hard iron dominates)."""

from dataclasses import replace

import numpy as np
import pytest

from compasscal import run_calibration
from compasscal.cli.main import main
from compasscal.core.errors import FitRefused
from compasscal.io import write_table
from compasscal.core.limits import EARTH_FIELD_WMM_UT
from compasscal.simulation import scenario
from compasscal.core.units import likely_units, units_hint


@pytest.fixture(scope="module")
def sim():
    return scenario("sphere", n=1500, seed=4)  # 50 uT field, in uT


def in_unit(sim, per_ut: float, hard_iron_ut: float, units: str):
    """The simulated recording written in another unit (``per_ut`` of it per uT) with a hard iron of
    ``hard_iron_ut`` along x that dominates |raw|."""
    rec = sim.recording
    mag = (rec.mag - sim.truth.offset + [hard_iron_ut, 0.0, 0.0]) * per_ut
    return replace(rec, mag=mag, units=units)


@pytest.mark.parametrize("true_unit,per_ut,given", [("nT", 1e3, "uT"), ("mgauss", 10.0, "uT"),
                                                    ("mgauss", 10.0, "gauss"), ("gauss", 0.01, "uT"),
                                                    ("uT", 1.0, "nT")])
def test_a_wrong_unit_is_refused_naming_the_likely_one(sim, true_unit, per_ut, given):
    # |raw| is ~6x the field: the hard iron (300 uT) dominates it, so |raw| alone would point to a wrong unit
    rec = in_unit(sim, per_ut, 300.0, given)
    assert np.median(np.linalg.norm(rec.mag, axis=1)) > 5 * 50.0 * per_ut
    with pytest.raises(FitRefused, match=f"implausible field strength.*likely --units {true_unit}\\b"):
        run_calibration(rec)


def test_likely_units_uses_earths_range_per_unit():
    lo, hi = EARTH_FIELD_WMM_UT
    assert [u for u, _ in likely_units(48000.0, "uT")] == ["nT"]
    assert likely_units(0.48, "counts")[0] == ("gauss", pytest.approx(48.0))
    # 1090 LSB/G (HMC5883L): 545 counts for 50 uT read as uT -> mgauss first (physical), counts named as well
    units = [u for u, _ in likely_units(545.0, "uT")]
    assert units[0] == "mgauss" and any("HMC5883L" in u for u in units)
    assert all(lo <= ut <= hi for _, ut in likely_units(545.0, "uT"))
    assert likely_units(float("nan"), "uT") == [] and likely_units(3.0, "uT") == []
    assert units_hint(3.0, "uT") == ""


def test_unitless_counts_get_the_likely_physical_unit_named(sim):
    rec = replace(in_unit(sim, 0.01, 300.0, "counts"), metadata={"units_source": "default"})
    notes = run_calibration(rec).calibration.warnings
    assert any("no unit given" in n and "--units gauss" in n for n in notes)


def test_cli_wrong_units_exit_3_names_the_option(sim, tmp_path, capsys):
    rec = in_unit(sim, 10.0, 300.0, "mgauss")
    path = tmp_path / "rec.csv"
    write_table(path, {"t": rec.t_s, "mx": rec.mag[:, 0], "my": rec.mag[:, 1], "mz": rec.mag[:, 2]})
    assert main(["calibrate", str(path), "--units", "uT", "-o", str(tmp_path / "cal.json")]) == 3
    assert "likely --units mgauss" in capsys.readouterr().err
