"""What ``heading`` already detects, it refuses (referee H1, M2): a dip of the wrong sign where the site is known,
a share of disturbed samples the heading page calls "Refused", a log of another compass; the advice names the flip
of what was given, and the calibration's own warnings are labelled as its fit's.

Simulated, noise-free and undistorted (an identity calibration), so each case differs from the right one by one
convention or one figure only: every threshold below is the rule's own, not a tolerance to the noise.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from compasscal.core.errors import FitRefused, InputError
from compasscal.data.axes import as_specific_force, remap
from compasscal.data.calibration import Calibration
from compasscal.heading.conventions import check_conventions
from compasscal.heading.table import REFUSED_DISTURBED_SHARE, calibration_warnings, compute_heading, refuse_disturbed
from compasscal.simulation import simulate

DIP_DEG = 65.0


@pytest.fixture(scope="module")
def clean():
    sim = simulate(1500, motion="tilt", noise_std=0.0, accel_noise_mps2=0.0, gyro_noise_rad_s=0.0,
                   offset=np.zeros(3), distortion=np.eye(3), dip_deg=DIP_DEG, seed=8)
    cal = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="truth",
                      frame="accelerometer")
    return sim.recording, cal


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


def test_disturbed_share_refused_from_the_pages_rule_on(clean):
    rec, cal = clean
    table = compute_heading(rec, cal)
    refuse_disturbed(table)   # the true calibration: nothing disturbed
    assert REFUSED_DISTURBED_SHARE == 0.5
    n = len(table)
    half = int(np.ceil(REFUSED_DISTURBED_SHARE * n))
    for count, refused in ((half - 1, False), (half, True)):
        mask = np.zeros(n, dtype=bool)
        mask[:count] = True
        marked = dataclasses.replace(table, disturbed=mask)
        if refused:
            with pytest.raises(FitRefused, match="refused from 50 % on"):
                refuse_disturbed(marked)
        else:
            refuse_disturbed(marked)


def test_disturbed_refusal_names_the_check_and_its_tolerance(clean):
    rec, cal = clean
    # a calibration whose field strength is 10 % off the data's: every sample's |b| is 0.909 of the expected
    scaled = dataclasses.replace(cal, field_strength=55.0)
    table = compute_heading(rec, scaled)
    assert table.disturbed_fraction == 1.0
    with pytest.raises(FitRefused) as err:
        refuse_disturbed(table)
    message = str(err.value)
    assert "\n" not in message and "100.0 % of the samples are disturbed" in message
    assert "|field| is 0.909 (median)" in message and "--field-tolerance-pct 5" in message
    assert "--dip-tolerance-deg" not in message   # the dip is the right one
    # the tolerance widened knowingly past the 9.1 %: accepted, the same headings
    wide = compute_heading(rec, scaled, field_tolerance_pct=10.0)
    refuse_disturbed(wide)
    np.testing.assert_array_equal(wide.heading_mag_deg, table.heading_mag_deg)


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
