"""Serial line formats: CSV with a header, positional numbers, MotionCal Raw:/Uni:, key=value; malformed lines."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.core.errors import InputError
from compasscal.live.lines import ACCEL_DETECT_SAMPLES, LineParser
from compasscal.core.units import STANDARD_GRAVITY_MPS2


def checked(p: LineParser, level: str) -> LineParser:
    """``p`` after the first samples have checked its stated accelerometer unit (``level``: a level reading in it):
    held back until there are enough of them, then passed on in m/s^2."""
    assert np.isnan(p.parse([f"1,2,3,{level}"] * (ACCEL_DETECT_SAMPLES - 1)).accel_mps2).all()
    np.testing.assert_allclose(p.parse([f"1,2,3,{level}"]).accel_mps2, [[0, 0, -STANDARD_GRAVITY_MPS2]])
    assert not p.notes, p.notes
    return p


def test_positional_three_six_and_nine_values():
    p = checked(LineParser(units="uT", accel_units="g", gyro_units="deg/s"), "0,0,-1")
    s = p.parse(["1,2,3", "4 5 6 0 0 -1", "7;8;9;0;0;-1;90;0;0"])
    assert s.mag.tolist() == [[1, 2, 3], [4, 5, 6], [7, 8, 9]] and s.units == "uT"
    assert np.isnan(s.accel_mps2[0]).all()
    np.testing.assert_allclose(s.accel_mps2[1:], [[0, 0, -STANDARD_GRAVITY_MPS2]] * 2)
    np.testing.assert_allclose(s.gyro_rad_s[2], [np.pi / 2, 0, 0])
    assert np.isnan(s.gyro_rad_s[:2]).all() and p.malformed == 0


def test_csv_header_names_columns_and_unit():
    p = LineParser(accel_units="mps2")
    s = p.parse(["t,ax,ay,az,mag_x_uT,mag_y_uT,mag_z_uT"] + [f"0.{k},0,0,-9.8,10,20,30" for k in range(20)]
                + ["0.1,0,0,-9.8,10,20,30", "0.2,0,0,-9.8,11,21,31"])
    s.mag, s.accel_mps2 = s.mag[-2:], s.accel_mps2[-2:]
    assert s.mag.tolist() == [[10, 20, 30], [11, 21, 31]] and p.units == "uT" and p.units_source == "header"
    np.testing.assert_allclose(s.accel_mps2[:, 2], -9.8)
    # --columns picks by name; a header without magnetometer columns is a malformed line
    p = LineParser(columns="b1,b2,b3")
    assert p.parse(["b1,b2,b3,x", "1,2,3,4"]).mag.tolist() == [[1, 2, 3]]
    p = LineParser()
    p.parse(["temperature,pressure"])
    assert p.malformed == 1


def test_motioncal_raw_and_uni_lines():
    # MotionCal's scales: 8192 counts per g, 16 counts per deg/s, 10 counts per uT
    p = LineParser(units="counts")
    s = p.parse(["Raw:0,0,8192,16,0,-32,250,-100,400", "Uni:0.0,0.0,9.81,0.1,0,0,25.0,-10.0,40.0"])
    assert p.units == "uT"  # whatever --units says: MotionCal lines are in uT
    np.testing.assert_allclose(s.mag, [[25.0, -10.0, 40.0], [25.0, -10.0, 40.0]])
    np.testing.assert_allclose(s.accel_mps2[0], [0, 0, STANDARD_GRAVITY_MPS2])
    np.testing.assert_allclose(s.gyro_rad_s[0], np.radians([1.0, 0.0, -2.0]))
    np.testing.assert_allclose(s.accel_mps2[1], [0, 0, 9.81])
    p.parse(["Raw:1,2,3"])
    assert p.malformed == 1


def test_key_value_lines():
    p = checked(LineParser(units="gauss", accel_units="g"), "0,0,-1")
    s = p.parse(["mx=0.1 my=-0.2 mz=0.4 ax=0 ay=0 az=-1", "magX: 0.2, magY: 0.1, magZ: 0.3"])
    np.testing.assert_allclose(s.mag, [[0.1, -0.2, 0.4], [0.2, 0.1, 0.3]])
    np.testing.assert_allclose(s.accel_mps2[0], [0, 0, -STANDARD_GRAVITY_MPS2])
    assert np.isnan(s.accel_mps2[1]).all()
    p.parse(["ax=1 ay=2 az=3"])  # no magnetometer
    assert p.malformed == 1


def test_malformed_lines_are_counted_never_fatal():
    p = LineParser()
    s = p.parse(["1,2,3", "garbage", "1,2", "1,2,x", "", "# comment", "\x00\x00", "4,5,6", "1,2,3,4"])
    assert s.mag.tolist() == [[1, 2, 3], [4, 5, 6]]
    assert p.malformed == 4 and p.malformed_examples[-1] == "1,2,3,4"
    assert p.units == "counts" and p.units_source == "default"


def test_accel_units_auto_detected_from_the_first_samples():
    p = LineParser(units="uT")
    g_rows = [f"1,2,3,0,0,{-1 - 0.001 * k}" for k in range(30)]
    assert np.isnan(p.parse(g_rows[:10]).accel_mps2).all()  # held back until the unit is known
    s = p.parse(g_rows[10:])
    np.testing.assert_allclose(s.accel_mps2[:, 2], [-(1 + 0.001 * k) * STANDARD_GRAVITY_MPS2 for k in range(10, 30)])
    p = LineParser(units="uT")
    p.parse([f"1,2,3,0,0,{-100 - k}" for k in range(25)])
    assert any("accelerometer magnitude" in n for n in p.notes)


@pytest.mark.parametrize("stated, level, fits", [("g", "0,0,-9.8", "mps2"), ("mps2", "0,0.1,-1", "g")])
def test_a_stated_accel_unit_that_contradicts_the_samples_is_refused_in_a_note(stated, level, fits):
    """--accel-units g on m/s^2 readings (and the reverse): the CSV reader's one line naming the unit that fits, as a
    note; the accelerometer is ignored rather than passed on 9.8x off (the old parser scaled it by the stated unit)."""
    p = LineParser(units="uT", accel_units=stated)
    p.parse([f"1,2,3,{level}"] * ACCEL_DETECT_SAMPLES)
    later = p.parse([f"1,2,3,{level}"] * 5)
    assert np.isnan(later.accel_mps2).all() and later.mag.shape == (5, 3)
    assert len(p.notes) == 1 and "\n" not in p.notes[0]
    assert f"--accel-units {stated}, but" in p.notes[0] and f"pass --accel-units {fits}" in p.notes[0]
    assert p.notes[0].endswith("(accelerometer ignored)")


def test_a_stated_accel_unit_that_fits_is_applied_after_the_check():
    p = LineParser(units="uT", accel_units="mps2")
    first = p.parse([f"1,2,3,0,0,{-9.8 - 0.01 * k}" for k in range(ACCEL_DETECT_SAMPLES + 3)])
    np.testing.assert_allclose(first.accel_mps2[:, 2], [-9.8 - 0.01 * k for k in range(ACCEL_DETECT_SAMPLES + 3)])
    assert not p.notes


def test_bad_options_are_input_errors():
    with pytest.raises(InputError):
        LineParser(columns="a,b")
    with pytest.raises(InputError):
        LineParser(accel_units="furlongs")
    with pytest.raises(InputError):
        LineParser(units="parsecs")
