"""Two leftovers of the headsafe review: the dip-sign refusal with ``--tilt level`` (the headings do not use the
accelerometer then, so its sign is warned about, not refused), and the magnetometer advice when ``--axes`` was
given (it names the --axes that mends the readings from the raw columns, composed with the mapping given, not a
change relative to the mapping's output).

Simulated and noise-free with the true (identity) calibration, so each case differs from the right one by one
convention only; every check below is known truth: following the advice removes the finding.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from _support.gyro_sim import SWAP_XY, hand_held
from _support.heading_sim import IDENTITY_CAL, clean_tilt
from compasscal.core.errors import InputError
from compasscal.data.axes import parse_axes, remap
from compasscal.heading.conventions import check_conventions
from compasscal.heading.table import compute_heading

DIP_DEG = 65.0
#: Berlin, IGRF inclination +68 deg (BROAD's site)
SITE = {"lat_deg": 52.51, "lon_deg": 13.32, "date": "2021-06-01"}
#: the magnetometer's z the other way, as a rotation (180 deg about x): frd <-> flu
TURN_X = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def clean():
    return clean_tilt(DIP_DEG), IDENTITY_CAL


def test_tilt_level_warns_of_the_accel_sign_instead_of_refusing(clean):
    rec, cal = clean
    negated = dataclasses.replace(rec, accel_mps2=-rec.accel_mps2)
    with pytest.raises(InputError, match="opposite sign"):   # the accelerometer tilts these headings: refused
        compute_heading(negated, cal, **SITE)
    level = compute_heading(negated, cal, tilt="level", **SITE)
    warned = [w for w in level.warnings if "opposite sign" in w]
    assert len(warned) == 1 and "--tilt level" in warned[0] and "pass --accel-sign gravity" in warned[0]
    # the level headings take the horizontal field only: exactly those of the right accelerometer
    right = compute_heading(rec, cal, tilt="level", **SITE)
    np.testing.assert_array_equal(level.heading_mag_deg, right.heading_mag_deg)
    assert not any("opposite sign" in w for w in right.warnings)


def test_the_dip_refusal_names_the_axes_that_mend_the_given_mapping(clean):
    rec, cal = clean
    given = parse_axes("rbd")   # the user's --axes; the magnetometer is really that mapping turned 180 deg about x
    raw = dataclasses.replace(rec, mag=rec.mag @ TURN_X @ given)    # raw = given^T TURN_X b, row-wise
    read = remap(raw, mag_axes="rbd", accel_axes="frd")
    with pytest.raises(InputError, match="opposite sign") as err:
        check_conventions(read, cal, expected_inclination_deg=DIP_DEG)
    message = str(err.value)
    assert "\n" not in message and "read with, --axes rbd" in message and "flu or enu" not in message
    spec, accel = re.search(r"pass --axes (\S+) --accel-axes (\S+):", message).groups()
    assert (spec, accel) == ("lbu", "frd")
    # followed, the readings are the true ones and nothing is found
    mended = remap(raw, mag_axes=spec, accel_axes=accel)
    np.testing.assert_allclose(mended.mag, rec.mag, atol=1e-9)
    assert check_conventions(mended, cal, expected_inclination_deg=DIP_DEG) == []
    # without a mapping given the advice is the z-up frames, as before
    plain = dataclasses.replace(rec, mag=rec.mag @ TURN_X)
    with pytest.raises(InputError, match="needs --axes flu or enu, with --accel-axes frd"):
        check_conventions(plain, cal, expected_inclination_deg=DIP_DEG)


def test_the_gyro_mirror_refusal_names_the_axes_composed_with_the_given_mapping():
    _, rec, b = hand_held(3000)
    given = parse_axes("rbd")
    # two magnetometer columns swapped behind the mapping the user gave: as read, the field is b with x, y swapped
    raw = dataclasses.replace(rec, mag=b @ SWAP_XY.T @ given)
    read = remap(raw, mag_axes="rbd", accel_axes="frd")
    with pytest.raises(InputError, match="mirrored against the gyro") as err:
        check_conventions(read, field_body=read.mag, refuse_gyro=True)
    message = str(err.value)
    spec = re.search(r"--axes (\S+!)", message).group(1)
    assert spec != "y,x,z!"   # the swap of the mapped axes, not of the raw columns the --axes maps
    assert "Give --accel-axes as well (frd if" in message
    mended = remap(raw, mag_axes=spec, accel_axes="frd")
    np.testing.assert_allclose(mended.mag, b, atol=1e-9)
    check_conventions(mended, field_body=mended.mag, refuse_gyro=True)   # no refusal: the sensors agree
