"""``calibrate --dip-deg D`` judges the sign of the dip the recording measures against D's: a measured dip that is
the mirror of D (an accelerometer read with the wrong sign, a mirrored axis, or the other hemisphere's D) is a
one-line refusal naming both values and the fixes; one of the opposite sign that is no mirror (a disturbance near
the magnetic equator) is a warning; where nothing is measured (no accelerometer) D is used as |D|, as before.
Simulated full rotation at dip +60 deg (``simulate``'s default), the accelerometer as logged or negated."""

from __future__ import annotations

import dataclasses

import pytest

from compasscal.cli.main import main
from compasscal.core.errors import InputError
from compasscal.data.recording import Recording
from compasscal.io import write_table
from compasscal.pipeline import run_calibration
from compasscal.simulation import simulate

TRUE_DIP = 60.0


@pytest.fixture(scope="module")
def sphere():
    """(as logged: measures +60 deg; the accelerometer negated: measures -60 deg)."""
    rec = simulate(1500, motion="sphere", noise_std=0.3, seed=11).recording
    return rec, dataclasses.replace(rec, accel_mps2=-rec.accel_mps2)


def _sign_notes(run) -> list[str]:
    return [w for w in run.calibration.warnings if "opposite sign" in w]


@pytest.mark.parametrize("which,given", [(0, -TRUE_DIP), (1, TRUE_DIP), (1, 50.0)])
def test_a_mirrored_dip_is_refused_naming_both_values(sphere, which, given):
    rec = sphere[which]
    measured = TRUE_DIP if which == 0 else -TRUE_DIP
    with pytest.raises(InputError) as err:
        run_calibration(rec, dip_deg=given)
    text = str(err.value)
    assert "\n" not in text
    assert f"the dip given ({given:+g} deg)" in text and f"{measured:+.1f} deg the recording measures" in text
    assert "--accel-sign gravity" in text and f"--dip-deg {-given:+g}" in text


@pytest.mark.parametrize("given", [TRUE_DIP, 55.0, 5.0, -5.0])
def test_the_same_sign_or_a_dip_near_the_equator_is_not_judged(sphere, given):
    """+-5: within 10 deg of the magnetic equator the site's sign says nothing (as heading's check)."""
    run = run_calibration(sphere[0], dip_deg=given)
    assert run.calibration.quality.prediction.dip_source == "measured"
    assert _sign_notes(run) == []


def test_the_opposite_sign_but_no_mirror_is_a_warning(sphere):
    """Measured -60 against a given +15: the mirror (-15) explains it no better than +15 does: a disturbed field
    or a wrong site, and the measured dip is what the prediction uses (heading is stated at it)."""
    run = run_calibration(sphere[1], dip_deg=15.0)
    (note,) = _sign_notes(run)
    assert "the dip given (+15 deg)" in note and "-60.0 deg" in note and "not its mirror" in note
    assert run.calibration.quality.prediction.dip_deg == pytest.approx(-TRUE_DIP, abs=0.5)


def test_without_an_accelerometer_the_given_dip_is_used_unjudged(sphere):
    rec = sphere[0]
    mag_only = Recording(mag=rec.mag, units=rec.units, t_s=rec.t_s)
    run = run_calibration(mag_only, model="full", dip_deg=-TRUE_DIP)
    pred = run.calibration.quality.prediction
    assert (pred.dip_source, pred.dip_deg) == ("given", TRUE_DIP) and _sign_notes(run) == []


def test_calibrate_refuses_in_one_line_and_writes_nothing(sphere, tmp_path, capsys):
    rec = sphere[1]
    path = tmp_path / "gravity.csv"
    write_table(path, {"t": rec.t_s, "mx": rec.mag[:, 0], "my": rec.mag[:, 1], "mz": rec.mag[:, 2],
                       "ax": rec.accel_mps2[:, 0], "ay": rec.accel_mps2[:, 1], "az": rec.accel_mps2[:, 2],
                       "gx": rec.gyro_rad_s[:, 0], "gy": rec.gyro_rad_s[:, 1], "gz": rec.gyro_rad_s[:, 2]})
    out = tmp_path / "cal.json"
    assert main(["calibrate", str(path), "--units", "uT", "--dip-deg", "60", "-q", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "opposite sign" in err and not out.exists()
    # read as it was logged, the same site's dip is accepted
    assert main(["calibrate", str(path), "--units", "uT", "--dip-deg", "60", "--accel-sign", "gravity", "-q",
                 "-o", str(out)]) == 0
    assert out.exists()
