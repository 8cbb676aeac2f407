"""``heading`` and ``apply`` refuse, on real recordings, what they already detect (referee H1, M1, M2): one line on
standard error, exit 2 (wrong input) or 3 (refused), no file written; the right input still exits 0 with the
numbers the API gives.

BROAD trial 24 (hand-held IMU, FLU axes, uT; recorded in Berlin: 52.51 N 13.32 E, IGRF inclination +68 deg) and
the dronekit ArduCopter log 171 (compass 0 device id 73225) against ArduPlane 4.2.3's log (device id 855297).
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from _support.shared_data import shared_data

from compasscal.cli.main import main
from compasscal.data.axes import remap
from compasscal.data.calibration import Calibration
from compasscal.heading.table import compute_heading
from compasscal.io import read_recording

SITE = ["--lat", "52.51", "--lon", "13.32", "--date", "2021-06-01"]


@pytest.fixture(scope="module")
def b24():
    return shared_data("real/broad/broad_24_disturbed_tapping_A.csv")


@pytest.fixture(scope="module")
def b24_cals(b24, tmp_path_factory):
    """Its calibration read rightly (specific force, the default) and with --accel-sign gravity (wrongly)."""
    out = tmp_path_factory.mktemp("b24")
    right, wrong = out / "b24.json", out / "b24g.json"
    assert main(["calibrate", str(b24), "--axes", "flu", "--units", "uT", "-o", str(right)]) == 0
    assert main(["calibrate", str(b24), "--axes", "flu", "--units", "uT", "--accel-sign", "gravity",
                 "-o", str(wrong)]) == 0
    return right, wrong


def _one_line_error(capsys) -> str:
    """The one error line (warnings may stand before it), no traceback."""
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert len(errors) == 1 and "Traceback" not in err, err
    return errors[0]


def _read_table(path):
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return {k: np.array([float(r[k]) if r[k] else np.nan for r in rows]) for k in rows[0]}


def test_calibrate_advises_dropping_the_accel_sign_it_was_given(b24_cals):
    warned = [w for w in Calibration.load(b24_cals[1]).warnings if "accelerometer reads z" in w]
    assert len(warned) == 1
    assert "drop --accel-sign gravity" in warned[0] and "pass --accel-sign gravity" not in warned[0]
    # --axes flu maps the accelerometer too: its flip is frd, not the flu already given
    assert "pass --accel-axes frd" in warned[0]


def test_heading_refuses_a_dip_of_the_wrong_sign_at_the_site(b24, b24_cals, tmp_path, capsys):
    out = tmp_path / "hg.csv"
    argv = ["heading", "--cal", str(b24_cals[1]), str(b24), "--axes", "flu", "--units", "uT", "--accel-sign",
            "gravity", *SITE, "-o", str(out)]
    capsys.readouterr()
    assert main(argv) == 2
    err = _one_line_error(capsys)
    assert "opposite sign of the site's model inclination +68.0 deg" in err and "drop --accel-sign gravity" in err
    assert not out.exists()
    # with --tilt level the headings do not use the accelerometer: its sign is warned about, not refused
    assert main(argv + ["--tilt", "level"]) == 0
    printed = capsys.readouterr().out
    warned = [line for line in printed.splitlines() if "opposite sign" in line]
    assert len(warned) == 1 and "(--tilt level) do not use the accelerometer" in warned[0]
    assert "drop --accel-sign gravity" in warned[0] and out.exists()


def test_heading_does_not_refuse_the_right_input_whose_field_reads_low_at_the_site(b24, b24_cals, tmp_path, capsys):
    # the right input at the site: the field there reads 0.89 of IGRF's in every sample (the lab's building), the dip
    # right, so every sample is flagged disturbed by the 5 % field check; a refusal from half of them disturbed on
    # refused every BROAD trial with a site (tuning and judging alike), so the share is stated, not refused
    out = tmp_path / "h.csv"
    capsys.readouterr()
    assert main(["heading", "--cal", str(b24_cals[0]), str(b24), "--axes", "flu", "--units", "uT", *SITE,
                 "-o", str(out)]) == 0
    assert "disturbed samples" in capsys.readouterr().out
    assert out.exists()


def test_the_right_input_still_exits_0_with_the_apis_numbers(b24, b24_cals, tmp_path, capsys):
    cal = Calibration.load(b24_cals[0])
    rec = remap(read_recording(b24, units="uT"), "flu")
    api = compute_heading(rec, cal)
    assert api.disturbed_fraction < 0.5   # without a site the reference is the recording's own field and dip
    out = tmp_path / "h.csv"
    assert main(["heading", "--cal", str(b24_cals[0]), str(b24), "--axes", "flu", "--units", "uT",
                 "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"disturbed samples (|field ratio - 1| > 5 % or |dip error| > 5 deg): {int(api.disturbed.sum())}" in printed
    table = _read_table(out)
    np.testing.assert_allclose(table["heading_mag_deg"], api.columns()["heading_mag_deg"], atol=1e-6)
    # at the site with the tolerance widened past the lab's 11 %: accepted, the same magnetic heading
    wide = tmp_path / "wide.csv"
    assert main(["heading", "--cal", str(b24_cals[0]), str(b24), "--axes", "flu", "--units", "uT", *SITE,
                 "--field-tolerance-pct", "15", "-o", str(wide)]) == 0
    np.testing.assert_array_equal(_read_table(wide)["heading_mag_deg"], table["heading_mag_deg"])


@pytest.mark.parametrize("command", ["apply", "heading"])
def test_another_axes_mapping_than_the_calibrations_is_refused(b24, b24_cals, tmp_path, capsys, command):
    out = tmp_path / "a.csv"
    argv = (["apply", str(b24_cals[0]), str(b24)] if command == "apply" else
            ["heading", "--cal", str(b24_cals[0]), str(b24)]) + ["--units", "uT", "-o", str(out)]
    capsys.readouterr()
    assert main(argv) == 2   # --axes forgotten
    err = _one_line_error(capsys)
    assert "fitted to readings mapped with --axes flu --accel-axes flu" in err and "pass --axes flu" in err
    assert not out.exists()
    # the same mapping written another way is the same mapping
    assert main(argv + ["--axes", "x,-y,-z"]) == 0


def test_apply_with_the_calibrations_mapping_writes_its_calibrated_readings(b24, b24_cals, tmp_path):
    out = tmp_path / "a.csv"
    assert main(["apply", str(b24_cals[0]), str(b24), "--axes", "flu", "--units", "uT", "-o", str(out)]) == 0
    cal = Calibration.load(b24_cals[0])
    rec = remap(read_recording(b24, units="uT"), "flu")
    table = _read_table(out)
    written = np.column_stack([table["mx"], table["my"], table["mz"]])
    # the CSV carries 9 significant digits of ~45 uT
    np.testing.assert_allclose(written[:50], cal.apply(rec.mag[:50]), atol=1e-6)


@pytest.fixture(scope="module")
def dronekit_cal(tmp_path_factory):
    log = shared_data("logs/dronekit_la_log171.bin")
    path = tmp_path_factory.mktemp("dk") / "dk.json"
    assert main(["flight", str(log), "-o", str(path)]) == 0
    return log, path


def test_heading_refuses_a_log_of_another_compass(dronekit_cal, tmp_path, capsys):
    other = shared_data("logs/arduplane_423_center_0003.bin")
    out = tmp_path / "h.csv"
    capsys.readouterr()
    assert main(["heading", "--cal", str(dronekit_cal[1]), str(other), "--signal-as-zero", "-o", str(out)]) == 2
    err = _one_line_error(capsys)
    assert "device id 73225" in err and "device id 855297" in err and "calibrate this log's compass" in err
    assert not out.exists()


def test_another_compass_of_the_same_log_names_the_instance_to_pick(dronekit_cal, tmp_path, capsys):
    log, cal = dronekit_cal
    capsys.readouterr()
    assert main(["apply", str(cal), str(log), "--instance", "1", "-o", str(tmp_path / "a.csv")]) == 2
    err = _one_line_error(capsys)
    assert "device id 73225" in err and "pass --instance 0" in err


def test_heading_on_the_fitted_log_labels_the_fits_warnings(dronekit_cal, tmp_path, capsys):
    log, cal = dronekit_cal
    capsys.readouterr()
    assert main(["heading", "--cal", str(cal), str(log), "-o", str(tmp_path / "h.csv")]) == 0
    fitted = Calibration.load(cal).warnings
    printed = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("warning: ")]
    assert fitted and all(f"warning: the calibration's fit (of this recording): {w}" in printed for w in fitted)
    assert not any(ln == f"warning: {w}" for w in fitted for ln in printed)


def test_a_stored_mapping_without_its_accelerometer_entry_follows_the_magnetometer():
    """Review of headsafe: a provenance ``axes`` holding only ``mag`` raised KeyError (a traceback); the accelerometer
    mapping follows the magnetometer's, as --accel-axes follows --axes, and a non-dict value is not checked."""
    import argparse
    from types import SimpleNamespace
    from compasscal.cli.common import require_same_axes
    from compasscal.core.errors import InputError
    args = argparse.Namespace(mag_axes="flu", accel_axes=None)
    require_same_axes(SimpleNamespace(metadata={"provenance": {"axes": {"mag": "flu"}}}), args)
    require_same_axes(SimpleNamespace(metadata={"provenance": {"axes": "flu"}}), args)
    with pytest.raises(InputError, match="pass --axes frd --accel-axes frd"):
        require_same_axes(SimpleNamespace(metadata={"provenance": {"axes": {"mag": "frd"}}}), args)


def test_a_fit_of_an_extracted_table_labels_its_warnings_as_this_recordings(tmp_path, capsys):
    """Review of headsafe: the calibration of a table `extract` wrote carries its source log's fingerprint, so heading
    on that same table said "(another recording: about that one)"; the provenance's extracted_table path tells."""
    table, cal, out = tmp_path / "tflu.csv", tmp_path / "tflu.json", tmp_path / "h.csv"
    assert main(["extract", str(shared_data("logs/arduplane_sitl_vtol.tlog")), "--axes", "flu", "-o", str(table),
                 "-q"]) == 0
    assert main(["calibrate", str(table), "--units", "mgauss", "-o", str(cal), "--no-report", "-q"]) == 0
    capsys.readouterr()
    assert main(["heading", str(table), "--cal", str(cal), "-o", str(out)]) == 0
    printed = capsys.readouterr()
    labelled = [line for line in (printed.out + printed.err).splitlines() if "the calibration's fit" in line]
    assert labelled and all("(of this recording)" in line for line in labelled)
