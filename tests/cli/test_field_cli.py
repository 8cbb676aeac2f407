"""``compasscal field`` subcommand (registered on a bare argparse parser, as the main CLI does)."""

from __future__ import annotations

import argparse
import json

import pytest

from compasscal.cli import field as field_cli
from compasscal.core.errors import FieldModelError, InputError
from compasscal.geomag import FieldModelWarning, field


def _run(argv, capsys):
    parser = argparse.ArgumentParser(prog="compasscal")
    field_cli.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["field", *argv])
    code = args.func(args)
    return code, capsys.readouterr().out


def test_table_output(capsys):
    code, out = _run(["--lat", "-33.9", "--lon", "18.4", "--date", "2026-03-01"], capsys)
    assert code == 0
    expected = field(-33.9, 18.4, 0.0, "2026-03-01")
    assert "WMM2025" in out and "WGS84 ellipsoid" in out
    assert f"{float(expected.declination_deg):.2f} +/- {float(expected.declination_uncertainty_deg):.2f}" in out
    assert "inclination" in out and "+/- 0.20" in out
    assert "grid variation" not in out and "WARNING" not in out


def test_json_output_uses_api_names(capsys):
    code, out = _run(["--lat", "80", "--lon", "0", "--alt-km", "100", "--date", "2027.5", "--json"], capsys)
    assert code == 0
    data = json.loads(out)
    expected = field(80.0, 0.0, 100.0, 2027.5).to_dict()
    for key, value in expected.items():
        assert data[key] == value
    assert data["date_decyear"] == 2027.5 and data["alt_km"] == 100.0
    assert round(data["declination_deg"], 2) == 2.16          # WMM2025 report table


def test_blackout_warning_in_table(capsys):
    _, out = _run(["--lat", "85.8", "--lon", "-139", "--date", "2026.0"], capsys)
    assert "blackout zone" in out and "grid variation" in out


def test_caution_warning_in_table(capsys):
    result = field(80.0, -96.0, 0.0, 2025.5)
    assert bool(result.caution) and not bool(result.blackout)
    _, out = _run(["--lat", "80", "--lon", "-96", "--date", "2025.5"], capsys)
    assert "caution zone" in out.lower()


def test_model_choice_and_default_date(capsys):
    code, out = _run(["--lat", "10", "--lon", "10", "--model", "igrf14"], capsys)
    assert code == 0 and "IGRF-14" in out


def test_errors_are_compasscal_exceptions(capsys):
    with pytest.raises(FieldModelError, match="--allow-extrapolation"):
        _run(["--lat", "10", "--lon", "10", "--date", "2031-03-01"], capsys)
    with pytest.raises(FieldModelError, match="altitude"):
        _run(["--lat", "10", "--lon", "10", "--alt-km", "900", "--date", "2026.0"], capsys)
    with pytest.raises(InputError, match="--date"):
        _run(["--lat", "10", "--lon", "10", "--date", "soon"], capsys)
    with pytest.warns(FieldModelWarning):
        code, _ = _run(["--lat", "10", "--lon", "10", "--date", "2031-03-01", "--allow-extrapolation"], capsys)
    assert code == 0


def test_no_msl_option():
    parser = argparse.ArgumentParser()
    field_cli.register(parser.add_subparsers(dest="command"))
    with pytest.raises(SystemExit):
        parser.parse_args(["field", "--lat", "1", "--lon", "1", "--msl"])
