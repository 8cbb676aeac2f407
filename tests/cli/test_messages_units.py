"""Messages that named the wrong thing: a field of 0.48 nT printed as "0.0 uT"; "--alt" for the option --alt-km;
"cannot convert raw counts to counts" for uT readings asked in counts; flight's --units help ("of a CSV ... else
uT") where the option replaces any log's unit and raw counts cannot be fitted to the field model."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.core.errors import InputError
from compasscal.core.units import convert_field, format_field_ut
from compasscal.quality.figures import judge_matrix
from _support.cli_errors import one_line


def test_a_tiny_field_is_printed_in_nt_not_as_zero():
    problems, _ = judge_matrix(np.zeros(3), np.eye(3), 0.00048, "uT", max_condition=10.0)
    assert any("implausible field strength 0.48 nT" in p for p in problems), problems
    assert format_field_ut(52.34) == "52.3 uT" and format_field_ut(5.0) == "5.0 uT"   # as before from 0.1 uT


@pytest.mark.parametrize("from_unit, to_unit", [("uT", "counts"), ("counts", "nT")])
def test_conversion_refusal_names_both_units(from_unit, to_unit):
    with pytest.raises(InputError) as err:
        convert_field(np.ones(3), from_unit, to_unit)
    assert f"cannot convert {from_unit} to {to_unit}" in str(err.value)
    assert "raw counts to counts" not in str(err.value)


@pytest.fixture(scope="module")
def flight_csv(tmp_path_factory):
    d = tmp_path_factory.mktemp("flight_msg")
    assert main(["simulate", "--scenario", "flight", "-n", "1500", "-o", str(d / "fl.csv"), "-q"]) == 0
    return d / "fl.csv"


def test_no_position_names_the_alt_km_option(flight_csv, tmp_path, capsys):
    table = np.genfromtxt(flight_csv, delimiter=",", names=True)
    keep = [n for n in table.dtype.names if n not in ("lat", "lon", "alt_m")]
    nopos = tmp_path / "nopos.csv"
    np.savetxt(nopos, np.column_stack([table[n] for n in keep]), delimiter=",", header=",".join(keep),
               comments="", fmt="%.10g")
    assert main(["flight", str(nopos), "--date", "2026-06-01", "-o", str(tmp_path / "f.json")]) == 2
    line = one_line(capsys, "--lat, --lon (and --alt-km)")
    assert "--alt)" not in line


def test_flight_refuses_units_counts_by_name(flight_csv, tmp_path, capsys):
    assert main(["flight", str(flight_csv), "--units", "counts", "-o", str(tmp_path / "f.json")]) == 2
    one_line(capsys, "--units counts", "physical unit", "uT")
    assert not (tmp_path / "f.json").exists()


def test_flight_units_help_says_what_it_does(capsys):
    with pytest.raises(SystemExit):
        main(["flight", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "replacing the one the log records" in text and "raw counts" in text
