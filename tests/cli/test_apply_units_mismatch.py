"""apply and heading on a real recording given in the wrong unit: exit 2, one line naming the unit that fits, nothing
written; in the right unit, exit 0 and the same numbers whatever unit the readings were exported in.

broad_02 (judging set; myon aktos-t, uT, maker-calibrated: hard iron 0.5 uT) is written out in uT, gauss, mgauss
and nT and calibrated once in uT. Read in any other unit its calibrated field is a power of ten off the calibration's
and the unit it is in calibrates to it (``data.unit_factor._magnitude_off``). With a hard iron the size of the field
(what a raw sensor carries: broad_02 plus 1.2 F, calibrated as such), readings 10x or 100x too small calibrate to
about -W o, within the magnitude check's 0.5-2 F (the case that passed before): they turn about -(1 - 1/m) W o, not
the origin (``_centre_off``), and that is named. The Python API (``write_calibrated_csv``, ``compute_heading``)
raises the same error."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.core.errors import InputError
from compasscal.core.units import FIELD_UNITS_UT
from compasscal.data.axes import parse_axes, remap
from compasscal.data.calibration import Calibration
from compasscal.heading.table import compute_heading
from compasscal.io import read_recording
from compasscal.io.calibrated_csv import ApplyOptions, write_calibrated_csv
from _support.cli_errors import one_line
from _support.shared_data import shared_data

UNITS = ("uT", "gauss", "mgauss", "nT")
#: the pairs a power of ten apart by 10x or 100x (uT-mgauss, uT-gauss, mgauss-nT), both ways
TEN_OR_HUNDRED = [(a, b) for a, b in itertools.permutations(UNITS, 2)
                  if round(abs(np.log10(FIELD_UNITS_UT[a] / FIELD_UNITS_UT[b]))) in (1, 2)]
#: a hard iron of 1.2 fields, in a fixed direction of the sensor's axes
HARD_IRON_FIELDS = 1.2
HARD_IRON_DIRECTION = np.array([0.6, -0.48, 0.64])


def _export(table: np.ndarray, path, unit: str, hard_iron_ut=np.zeros(3)) -> None:
    """broad_02's table with its magnetometer columns (uT) plus ``hard_iron_ut``, written in ``unit``."""
    out = table.copy()
    out[:, 1:4] = (out[:, 1:4] + hard_iron_ut) / FIELD_UNITS_UT[unit]
    np.savetxt(path, out, delimiter=",", header="t,mx,my,mz,ax,ay,az,gx,gy,gz", comments="", fmt="%.10g")


def _recordings(tmp, name: str, hard_iron_ut) -> tuple[dict, object]:
    """(unit -> broad_02 written in it, the calibration fitted to it in uT)."""
    table = np.genfromtxt(shared_data("real/broad_02_undisturbed_slow_rotation_B.csv"), delimiter=",",
                          skip_header=1)
    files = {unit: tmp / f"{name}_{unit}.csv" for unit in UNITS}
    for unit, path in files.items():
        _export(table, path, unit, hard_iron_ut)
    cal = tmp / f"{name}_cal.json"
    assert main(["calibrate", str(files["uT"]), "--units", "uT", "--axes", "flu", "-o", str(cal), "-q"]) == 0
    return files, cal


@pytest.fixture(scope="module")
def as_recorded(tmp_path_factory):
    return _recordings(tmp_path_factory.mktemp("units_mismatch"), "recorded", np.zeros(3))


@pytest.fixture(scope="module")
def with_hard_iron(tmp_path_factory, as_recorded):
    field_ut = Calibration.load(as_recorded[1]).field_strength
    hard_iron = HARD_IRON_FIELDS * field_ut * HARD_IRON_DIRECTION / np.linalg.norm(HARD_IRON_DIRECTION)
    return _recordings(tmp_path_factory.mktemp("units_mismatch_hi"), "hard_iron", hard_iron)


def _apply(cal, path, unit, out) -> list[str]:
    return ["apply", str(cal), str(path), "--units", unit, "--axes", "flu", "-o", str(out)]


def _heading(cal, path, unit, out) -> list[str]:
    return ["heading", str(path), "--cal", str(cal), "--units", unit, "--axes", "flu", "-o", str(out)]


def _refused(capsys, argv, out, *words) -> None:
    """exit 2, one line naming ``words``, nothing written."""
    capsys.readouterr()
    assert main(argv) == 2
    one_line(capsys, *words)
    assert not out.exists()


# apply on every wrong unit; heading (slower: the field model, the tilt) on the 10x and 100x ones
@pytest.mark.parametrize("command,true,stated", [("apply", *pair) for pair in itertools.permutations(UNITS, 2)]
                         + [("heading", *pair) for pair in TEN_OR_HUNDRED])
def test_the_unit_the_readings_are_in_is_named(as_recorded, command, true, stated, capsys, tmp_path):
    files, cal = as_recorded
    out = tmp_path / "out.csv"
    _refused(capsys, {"apply": _apply, "heading": _heading}[command](cal, files[true], stated, out), out,
             f"not in {stated}", f"pass --units {true}")


def _numbers(path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", skip_header=1)


def test_the_right_unit_gives_the_same_numbers_whatever_the_export(as_recorded, tmp_path):
    """L7: a uT calibration on the same readings exported in gauss (mgauss, nT) with that --units: converted, then
    calibrated, the uT result to the last written digit; and a gauss calibration (fitted to the gauss export) on uT
    readings gives the same field in gauss."""
    files, cal = as_recorded
    written = {}
    for unit in UNITS:
        written[unit] = tmp_path / f"applied_{unit}.csv"
        assert main(_apply(cal, files[unit], unit, written[unit]) + ["-q"]) == 0
    reference = _numbers(written["uT"])
    for unit in UNITS[1:]:
        np.testing.assert_allclose(_numbers(written[unit]), reference, rtol=1e-9, atol=0)
    cal_gauss, in_gauss = tmp_path / "cal_gauss.json", tmp_path / "applied_gauss_cal.csv"
    assert main(["calibrate", str(files["gauss"]), "--units", "gauss", "--axes", "flu", "-o", str(cal_gauss),
                 "-q"]) == 0
    assert main(_apply(cal_gauss, files["uT"], "uT", in_gauss) + ["-q"]) == 0
    gauss = _numbers(in_gauss)
    np.testing.assert_allclose(gauss[:, 1:4] * FIELD_UNITS_UT["gauss"], reference[:, 1:4], rtol=1e-6,
                               atol=1e-6 * Calibration.load(cal).field_strength)


@pytest.mark.parametrize("true,stated", [("uT", "mgauss"), ("gauss", "uT"), ("mgauss", "nT"), ("gauss", "mgauss")])
@pytest.mark.parametrize("command", ["apply", "heading"])
def test_a_hard_iron_the_size_of_the_field_hides_the_magnitude_not_the_centre(with_hard_iron, true, stated, command,
                                                                              capsys, tmp_path):
    """Readings 10x, 100x (and 1000x) too small with a hard iron of 1.2 F: the magnitude check alone passes them
    (asserted from the right unit's output: c_stated = c / m - (1 - 1/m) W o), the centre does not."""
    files, cal = with_hard_iron
    calibration = Calibration.load(cal)
    right = tmp_path / "right.csv"
    assert main(_apply(cal, files[true], true, right) + ["-q"]) == 0
    factor = FIELD_UNITS_UT[true] / FIELD_UNITS_UT[stated]
    misread = _numbers(right)[:, 1:4] / factor - (1.0 - 1.0 / factor) * (calibration.matrix @ calibration.offset)
    ratio = np.nanmedian(np.linalg.norm(misread, axis=1)) / calibration.field_strength
    assert 0.5 < ratio < 2.0   # the case: within the magnitude check's range
    out = tmp_path / "out.csv"
    _refused(capsys, {"apply": _apply, "heading": _heading}[command](cal, files[true], stated, out), out,
             f"not in {stated}", "turn about a point", f"pass --units {true}")
    assert main({"apply": _apply, "heading": _heading}[command](cal, files[true], true, out)) == 0
    assert out.exists()


@pytest.mark.parametrize("fixture", ["as_recorded", "with_hard_iron"])
def test_the_python_api_raises_the_same_error(fixture, request, tmp_path, capsys):
    files, cal = request.getfixturevalue(fixture)
    calibration = Calibration.load(cal)
    out = tmp_path / "out.csv"
    capsys.readouterr()
    assert main(_apply(cal, files["uT"], "mgauss", out)) == 2
    cli_line = one_line(capsys, "pass --units uT")
    options = ApplyOptions(units="mgauss", mag_axes="flu", accel_axes="flu")
    with pytest.raises(InputError) as applied:
        write_calibrated_csv(calibration, files["uT"], out, options)
    assert not out.exists()
    assert str(applied.value) in cli_line
    with pytest.raises(InputError) as heading:
        compute_heading(remap(read_recording(files["uT"], units="mgauss"), mag_axes="flu", accel_axes="flu"),
                        calibration)
    assert "not in mgauss" in str(heading.value) and "pass --units uT" in str(heading.value)



def test_a_cross_calibration_in_the_right_unit_is_not_refused(tmp_path, capsys):
    """Review of the centre check: broad_01's first 60 s plus a hard iron of ~1 field (a raw sensor), applied in its
    right unit (uT) with broad_31's full calibration moved by the same hard iron (the same sensor type, another
    recording), was refused as "pass --units nT" (and nT then as near zero): a smaller unit's centre, ~1000 fields
    away, made its "sphere" a plane across W o. Only units the readings would be too small in are candidates now."""
    cal_path = tmp_path / "b31.json"
    source = str(shared_data("real/broad/broad_31_disturbed_stationary_magnet_D.csv"))
    assert main(["calibrate", source, "--axes", "flu", "--units", "uT", "--model", "full", "--max-heading-error", "30", "--no-report", "-q",
                 "-o", str(cal_path)]) == 0
    cal = Calibration.load(cal_path)
    direction = np.array([0.14, -0.73, -0.67]) / np.linalg.norm([0.14, -0.73, -0.67])
    offset = np.linalg.solve(cal.matrix, direction * cal.field_strength)   # a hard iron of 1 field, body axes
    doc = json.loads(cal_path.read_text())
    doc["offset"] = offset.tolist()
    moved = tmp_path / "b31_hi.json"
    moved.write_text(json.dumps(doc))
    table = np.genfromtxt(shared_data("real/broad/broad_01_undisturbed_slow_rotation_A.csv"), delimiter=",",
                          skip_header=1)
    window = table[: int(60 * len(table) / (table[-1, 0] - table[0, 0]))].copy()
    window[:, 1:4] += parse_axes("flu").T @ (offset - cal.offset)   # the same hard iron in the sensor's axes
    rec = tmp_path / "b01_60s_hi.csv"
    np.savetxt(rec, window, delimiter=",", header="t,mx,my,mz,ax,ay,az,gx,gy,gz", comments="", fmt="%.10g")
    capsys.readouterr()
    assert main(["apply", str(moved), str(rec), "--units", "uT", "--axes", "flu", "-o", str(tmp_path / "o.csv")]) == 0
