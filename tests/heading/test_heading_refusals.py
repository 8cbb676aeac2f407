"""What ``heading`` already detects, it refuses (referee H1, M2): a dip of the wrong sign where the site is known,
a log of another compass; the advice names the flip
of what was given, and the calibration's own warnings are labelled as its fit's.

Simulated, noise-free and undistorted (an identity calibration), so each case differs from the right one by one
convention or one figure only: every threshold below is the rule's own, not a tolerance to the noise.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from _support.heading_sim import IDENTITY_CAL, clean_tilt
from compasscal.core.errors import InputError
from compasscal.data.axes import as_specific_force, remap
from compasscal.heading.conventions import check_conventions
from compasscal.heading.table import calibration_warnings, compute_heading

DIP_DEG = 65.0


@pytest.fixture(scope="module")
def clean():
    return clean_tilt(DIP_DEG), IDENTITY_CAL


def _negated(rec):
    """The accelerometer as a driver that logs the gravity direction gives it."""
    return dataclasses.replace(rec, accel_mps2=-rec.accel_mps2)


def test_a_dip_of_the_wrong_sign_at_a_known_site_is_refused_naming_accel_sign(clean):
    rec, cal = clean
    with pytest.raises(InputError, match="opposite sign") as err:
        check_conventions(_negated(rec), cal, expected_inclination_deg=DIP_DEG)
    message = str(err.value)
    assert "\n" not in message and "pass --accel-sign gravity" in message and "--axes" in message
    # the right input, and the same input without a site (the sign is then the hemisphere's: not judged)
    assert check_conventions(rec, cal, expected_inclination_deg=DIP_DEG) == []
    assert not any("opposite sign" in w for w in check_conventions(_negated(rec), cal))


def test_the_advice_names_the_flip_of_the_accel_sign_given(clean):
    rec, cal = clean
    # read with --accel-sign gravity from a log of specific force: negated on reading, wrongly
    read_as_gravity = as_specific_force(rec, "gravity")
    gravity_up = check_conventions(read_as_gravity)
    assert len(gravity_up) == 1 and "drop --accel-sign gravity" in gravity_up[0]
    assert "pass --accel-sign gravity" not in gravity_up[0]
    with pytest.raises(InputError, match="drop --accel-sign gravity"):
        check_conventions(read_as_gravity, cal, expected_inclination_deg=DIP_DEG)
    # not given: the advice is to give it, as before
    assert "pass --accel-sign gravity" in check_conventions(_negated(rec))[0]


def test_the_advice_names_the_flip_of_the_accel_axes_given(clean):
    rec, _ = clean
    # an FRD accelerometer read with --accel-axes flu: its z reads up; the flip of flu is frd (180 deg about x)
    warned = check_conventions(remap(rec, mag_axes="flu", accel_axes="flu"))
    assert len(warned) == 1 and "pass --accel-axes frd" in warned[0] and "flu or enu" not in warned[0]
    # read with no mapping, the advice is the z-up frames
    assert "pass --accel-axes flu or enu" in check_conventions(_negated(rec))[0]


def test_compute_heading_refuses_the_wrong_sign_where_the_site_is_known(clean):
    rec, cal = clean
    site = {"lat_deg": 52.51, "lon_deg": 13.32, "date": "2021-06-01"}   # inclination +68 deg
    with pytest.raises(InputError, match="opposite sign"):
        compute_heading(_negated(rec), cal, **site)
    # without a site the reference dip is the recording's own: nothing can tell the sign, the heading is given
    table = compute_heading(_negated(rec), cal)
    assert table.reference_dip_source == "median measured dip (no model)"


def test_calibration_warnings_are_labelled_as_the_fits(clean, tmp_path):
    rec, cal = clean
    fitted, other = tmp_path / "fitted.csv", tmp_path / "other.csv"
    fitted.write_text("a\n")
    other.write_text("b\n")
    from compasscal.data.provenance import recording_fingerprint

    said = dataclasses.replace(cal, warnings=["the fit left 3 samples out"],
                               metadata={"source": str(fitted), "provenance": {
                                   "source_format": "csv", "fingerprint": recording_fingerprint(fitted)}})
    assert calibration_warnings(said, dataclasses.replace(rec, source=str(fitted))) == [
        "the calibration's fit (of this recording): the fit left 3 samples out"]
    assert calibration_warnings(said, dataclasses.replace(rec, source=str(other))) == [
        "the calibration's fit of fitted.csv (another recording: about that one): the fit left 3 samples out"]
    # no fingerprint to tell: named, not said to be another
    unknown = dataclasses.replace(said, metadata={"source": str(fitted)})
    assert calibration_warnings(unknown, rec) == ["the calibration's fit of fitted.csv: the fit left 3 samples out"]
    table = compute_heading(dataclasses.replace(rec, source=str(other)), said)
    assert not any(w == "the fit left 3 samples out" for w in table.warnings)


def _level_truth(dip_deg: float):
    rec = clean_tilt(dip_deg)
    return rec, IDENTITY_CAL.apply(rec.mag)


def test_a_dip_across_zero_near_the_magnetic_equator_is_warned_not_refused():
    """Review of headsafe: a disturbance near the magnetic equator moves the dip across zero without mirroring it
    (simulated +6 deg against Singapore's model -12.9 deg was refused, advising a flag that would make every heading
    wrong); only a dip near the mirror of the site's inclination is refused."""
    from compasscal.heading.conventions import _dip_sign
    rec, field = _level_truth(6.0)
    warned = _dip_sign(rec, field, -12.9)   # +6 is 6.9 deg from the mirror, 18.9 from the model: not its mirror
    assert len(warned) == 1 and "not its mirror" in warned[0]
    rec, field = _level_truth(12.0)
    with pytest.raises(InputError, match="opposite sign"):
        _dip_sign(rec, field, -12.9)        # +12 is the mirror's, 0.9 deg off
