"""CSV input: columns by name, units, and every kind of bad input gives an InputError naming the problem."""

import numpy as np
import pytest

from compasscal.core.errors import InputError
from compasscal.io.csv import read_csv
from compasscal.core.units import STANDARD_GRAVITY_MPS2


def write(tmp_path, text, name="rec.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("header", ["mx,my,mz", "mag_x,mag_y,mag_z", "magX,magY,magZ", "Mx,My,Mz",
                                    "mx_uT,my_uT,mz_uT", "Mag X [uT],Mag Y [uT],Mag Z [uT]"])
def test_columns_found_by_name(tmp_path, header):
    rec = read_csv(write(tmp_path, f"{header}\n1,2,3\n4,5,6\n"))
    np.testing.assert_array_equal(rec.mag, [[1, 2, 3], [4, 5, 6]])
    assert rec.mag.dtype == np.float64


def test_units_from_header_and_option(tmp_path):
    assert read_csv(write(tmp_path, "mx_uT,my_uT,mz_uT\n1,2,3\n")).units == "uT"
    assert read_csv(write(tmp_path, "mx,my,mz\n1,2,3\n")).units == "counts"
    assert read_csv(write(tmp_path, "mx,my,mz\n1,2,3\n"), units="gauss").units == "gauss"
    with pytest.raises(InputError, match="unknown field unit"):
        read_csv(write(tmp_path, "mx,my,mz\n1,2,3\n"), units="furlong")


def test_accel_in_g_detected_and_converted(tmp_path):
    rec = read_csv(write(tmp_path, "t,mx,my,mz,ax,ay,az\n0,1,2,3,0,0,-1\n1,1,2,3,0,0.01,-1\n"))
    np.testing.assert_allclose(rec.accel_mps2[0], [0, 0, -STANDARD_GRAVITY_MPS2])
    np.testing.assert_array_equal(rec.t_s, [0, 1])


def test_gyro_deg_per_s(tmp_path):
    rec = read_csv(write(tmp_path, "mx,my,mz,ax,ay,az,gx,gy,gz\n1,2,3,0,0,-9.8,180,0,0\n"), gyro_units="deg/s")
    np.testing.assert_allclose(rec.gyro_rad_s[0], [np.pi, 0, 0])


def test_explicit_columns(tmp_path):
    rec = read_csv(write(tmp_path, "a,b,c,d\n1,2,3,4\n"), columns="b,c,d")
    np.testing.assert_array_equal(rec.mag, [[2, 3, 4]])
    with pytest.raises(InputError, match="not in header"):
        read_csv(write(tmp_path, "a,b,c,d\n1,2,3,4\n"), columns="b,c,e")


def test_empty_cells_and_nan_become_nan(tmp_path):
    rec = read_csv(write(tmp_path, "mx,my,mz\n1,2,3\n,5,6\nnan,inf,1\n"))
    assert np.isnan(rec.mag[1, 0]) and np.isnan(rec.mag[2, 0]) and np.isinf(rec.mag[2, 1])


@pytest.mark.parametrize("content, message", [
    ("", "empty"),
    ("mx,my,mz\n", "no data rows"),
    ("1,2,3\n4,5,6\n", "first row holds numbers"),
    ("x1,x2,x3\n1,2,3\n", "no magnetometer columns"),
    ("mx,my,mz\n1,2,abc\n", "row 2, column 'mz': 'abc' is not a number"),
    ("mx,my,mz\n1,2,3\n1,2\n", "row 3 has a different number of cells"),
])
def test_bad_csv_is_refused_with_the_reason(tmp_path, content, message):
    with pytest.raises(InputError, match=message):
        read_csv(write(tmp_path, content))


def test_binary_and_missing_files(tmp_path):
    path = tmp_path / "blob.csv"
    path.write_bytes(b"\x89PNG\x00\x00\x01\x02" * 10)
    with pytest.raises(InputError, match="binary"):
        read_csv(path)
    with pytest.raises(InputError, match="no such file"):
        read_csv(tmp_path / "nope.csv")
    with pytest.raises(InputError, match="directory"):
        read_csv(tmp_path)


def test_accel_magnitude_neither_g_nor_mps2(tmp_path):
    with pytest.raises(InputError, match="accelerometer magnitude"):
        read_csv(write(tmp_path, "mx,my,mz,ax,ay,az\n1,2,3,0,0,-100\n"))


@pytest.mark.parametrize("header, scale", [("t", 1.0), ("time", 1.0), ("time_us", 1e-6), ("TimeUS", 1e-6),
                                           ("t_ms", 1e-3), ("timestamp [ms]", 1e-3), ("time_s", 1.0)])
def test_time_column_units(tmp_path, header, scale):
    rec = read_csv(write(tmp_path, f"{header},mx,my,mz\n0,1,2,3\n1000,1,2,4\n"))
    np.testing.assert_allclose(rec.t_s, [0.0, 1000.0 * scale])


def test_unix_times_keep_their_resolution(tmp_path):
    from compasscal.io import write_table

    t = 1_700_000_000.0 + np.arange(5) * 0.01
    write_table(tmp_path / "t.csv", {"t": t, "mx": np.ones(5), "my": np.zeros(5), "mz": np.zeros(5)})
    back = read_csv(tmp_path / "t.csv")
    np.testing.assert_allclose(back.t_s, t, rtol=0, atol=1e-5)
    assert (tmp_path / "t.csv").read_text().splitlines()[2].startswith("1700000000.01,1,0,0")
