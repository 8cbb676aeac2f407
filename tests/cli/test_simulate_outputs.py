"""simulate writes CSV text only: an output named .ulg or .bin (which the printed 'fit with: compasscal flight
simf.ulg' then failed to read) is refused in one line naming .csv, nothing written; and two outputs whose truth is
the same <stem>.truth.json (a plain sim.csv and a vehicle simulation -o sim) do not replace each other's truth."""

from __future__ import annotations

import json

import pytest

from compasscal.cli.main import main
from _support.cli_errors import one_line


@pytest.mark.parametrize("scenario", [[], ["--scenario", "flight"]])
@pytest.mark.parametrize("name", ["simf.ulg", "simf.bin", "simf"])
def test_output_that_is_not_a_csv_name_is_refused(tmp_path, capsys, scenario, name):
    out = tmp_path / name
    assert main(["simulate", *scenario, "-n", "20", "-o", str(out)]) == 2
    one_line(capsys, "simulate writes CSV only", ".csv")
    assert list(tmp_path.iterdir()) == []


def test_vehicle_does_not_replace_a_plain_simulations_truth(tmp_path, capsys):
    assert main(["simulate", "-n", "20", "-o", str(tmp_path / "sim.csv"), "-q"]) == 0
    before = (tmp_path / "sim.truth.json").read_text()
    assert json.loads(before)["recording"] == "sim.csv"
    assert main(["simulate", "--scenario", "vehicle", "-n", "20", "-o", str(tmp_path / "sim")]) == 2
    one_line(capsys, "sim.truth.json is the truth of sim.csv", "another -o name")
    assert (tmp_path / "sim.truth.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim.csv", "sim.truth.json"]


def test_plain_does_not_replace_a_vehicle_simulations_truth(tmp_path, capsys):
    assert main(["simulate", "--scenario", "vehicle", "-n", "20", "-o", str(tmp_path / "veh"), "-q"]) == 0
    before = (tmp_path / "veh.truth.json").read_text()
    assert main(["simulate", "--scenario", "flight", "-n", "20", "-o", str(tmp_path / "veh.csv")]) == 2
    one_line(capsys, "veh.truth.json is the truth of veh_bench.csv")
    assert (tmp_path / "veh.truth.json").read_text() == before and not (tmp_path / "veh.csv").exists()


def test_the_same_output_again_replaces_its_own_truth(tmp_path):
    out = tmp_path / "sim.csv"
    assert main(["simulate", "-n", "20", "-o", str(out), "-q"]) == 0
    assert main(["simulate", "--scenario", "flight", "-n", "20", "-o", str(out), "-q"]) == 0   # the same CSV
    assert json.loads((tmp_path / "sim.truth.json").read_text())["recording"] == "sim.csv"
    assert main(["simulate", "--scenario", "vehicle", "-n", "20", "-o", str(tmp_path / "veh"), "-q"]) == 0
    assert main(["simulate", "--scenario", "vehicle", "-n", "30", "-o", str(tmp_path / "veh"), "-q"]) == 0
