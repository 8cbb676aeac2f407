"""Every option value that cannot be meant is refused in one line naming the option; nothing is written."""

import pytest

from compasscal.cli.main import main
from compasscal.geomag import decimal_year
from compasscal.core.errors import InputError


def run_one_line(capsys, argv):
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return code, err[0]


@pytest.mark.parametrize("extra,named", [
    (["-n", "1"], "--samples"), (["-n", "0"], "--samples"), (["--scenario", "paper", "-n", "1"], "--samples"),
    (["--seed", "-1"], "--seed"), (["--noise", "-1"], "--noise"), (["--noise", "nan"], "--noise"),
    (["--scenario", "vehicle", "--noise", "-1"], "--noise"),
    (["--scenario", "vehicle", "--vehicle-tilt", "nan"], "--vehicle-tilt"),
    (["--scenario", "vehicle", "--vehicle-tilt", "-90"], "--vehicle-tilt"),
    (["--scenario", "vehicle", "--vehicle-soft-iron", "nan"], "--vehicle-soft-iron"),
    (["--scenario", "vehicle", "--vehicle-soft-iron", "-5"], "--vehicle-soft-iron"),
])
def test_simulate_options(tmp_path, capsys, extra, named):
    code, line = run_one_line(capsys, ["simulate", *extra, "-o", str(tmp_path / "s.csv")])
    assert code == 2 and named in line and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("extra,named", [
    (["--lat", "0", "--lon", "1000"], "--lon"), (["--lat", "91", "--lon", "0"], "--lat"),
    (["--lat", "nan", "--lon", "0"], "--lat"), (["--lat", "0", "--lon", "0", "--alt-km", "inf"], "--alt-km"),
    (["--lat", "0", "--lon", "0", "--date", "2026-13-01"], "--date"),
    (["--lat", "0", "--lon", "0", "--date", "99999999.5"], "--date"),
])
def test_field_options(capsys, extra, named):
    code, line = run_one_line(capsys, ["field", *extra])
    assert code == 2 and named in line


def test_basic_iso_date_is_the_date_not_a_year(capsys):
    assert decimal_year("20260501") == decimal_year("2026-05-01")
    assert main(["field", "--lat", "47", "--lon", "8", "--date", "20260501", "--json"]) == 0
    assert '"date_decyear": 2026.32' in capsys.readouterr().out


@pytest.mark.parametrize("text", ["20261301", "-3", "1e5", "nan", "2026-02-30", "yesterday"])
def test_impossible_dates_refused(text):
    with pytest.raises(InputError, match="date"):
        decimal_year(text)


@pytest.mark.parametrize("plan,named", [
    (b"lat = true\nlon = 8\n", "lat"), (b"units = [\"uT\"]\n", "units"), (b"turn = 3\n", "turn"),
    (b"method = [\"paper\"]\n", "method"), (b"instance = 1.5\n", "instance"), (b"lat = nan\n", "lat"),
    (b"\xff\xfe = 1\n", "UTF-8"), (b"lat = [[[[1]]]]\n", "lat"), (b"compare = 1\n", "compare"),
])
def test_vehicle_plan_values(tmp_path, capsys, plan, named):
    path = tmp_path / "plan.toml"
    path.write_bytes(plan)
    code, line = run_one_line(capsys, ["vehicle", str(path), "-o", str(tmp_path / "cal.json")])
    assert code == 2 and named in line and not (tmp_path / "cal.json").exists()


@pytest.mark.parametrize("extra,named", [(["--field-strength", "-1"], "--field-strength"),
                                         (["--max-heading-error", "nan"], "--max-heading-error")])
def test_calibrate_options(tmp_path, capsys, extra, named):
    rec = tmp_path / "r.csv"
    rec.write_text("mx,my,mz\n1,2,3\n")
    code, line = run_one_line(capsys, ["calibrate", str(rec), *extra, "-o", str(tmp_path / "c.json")])
    assert code == 2 and named in line and not (tmp_path / "c.json").exists()
