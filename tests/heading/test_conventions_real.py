"""The gyro-against-magnetometer check on a TUNING recording (benchmarks/real/manifest.toml: broad_03, hand-held slow
rotation): the referee's mirrored columns (H1) and wrong gyro units (H2) are refused with a one-line error naming
the option to fix; the recording as it should be read is not."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from _support.shared_data import shared_data
from compasscal.cli.main import main
from compasscal.core.errors import InputError
from compasscal.data.axes import remap
from compasscal.heading.conventions import GYRO_SHARE_MAX
from compasscal.io import read_recording
from compasscal.pipeline import kinematic, run_calibration

BROAD_03 = "real/broad/broad_03_undisturbed_slow_rotation_C.csv"


def test_mirrored_columns_are_refused_with_one_line_naming_columns(tmp_path, capsys):
    """H1: mx and my swapped were accepted (sphere, predicted 1.78 deg) for a heading ~51-55 deg wrong."""
    path = shared_data(BROAD_03)
    out = tmp_path / "m.json"
    capsys.readouterr()
    rc = main(["calibrate", str(path), "--units", "uT", "--axes", "flu", "--columns", "my,mx,mz,ax,ay,az,gx,gy,gz",
               "-o", str(out), "-q"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and not out.exists()
    assert len(err.splitlines()) == 1 and "--columns" in err and "mirrored" in err


@pytest.mark.parametrize("factor, fix", [(None, "--gyro-units rad/s"), (np.degrees(1.0), "--gyro-units deg/s")])
def test_wrong_gyro_units_are_refused_naming_gyro_units(factor, fix):
    """H2: rad/s data read as deg/s (a different model, no lag, accepted) and the reverse."""
    path = shared_data(BROAD_03)
    rec = remap(read_recording(path, units="uT", gyro_units="deg/s" if factor is None else "rad/s"), "flu")
    if factor is not None:
        rec = dataclasses.replace(rec, gyro_rad_s=rec.gyro_rad_s * factor)
    with pytest.raises(InputError, match=fix):
        run_calibration(rec)


def test_broad_03_as_it_should_be_read_passes():
    rec = remap(read_recording(shared_data(BROAD_03), units="uT"), "flu")
    run = run_calibration(rec)
    assert not any("the gyro does not explain" in n for n in run.notes)
    figures = kinematic.gyro_agreement(rec, run.calibration.apply(rec.mag))
    assert figures is not None and figures["share"] < 0.2 * GYRO_SHARE_MAX   # 0.025 measured


def test_the_not_checked_line_says_agreed_only_where_the_heading_rate_check_agreed():
    """vn100 (a car: the field turns ~5 deg per 1-s pair, too little for the gyro check) with my negated: the
    heading-rate check warns that the heading turns against the gyro, so the "not checked" line must not add that it
    agreed (review of gyrofix); read as recorded, it agrees and says so."""
    from compasscal.data.calibration import Calibration
    from compasscal.heading.conventions import check_conventions
    rec = read_recording(shared_data("real/vn100_car_circles_aryaman.csv"), units="gauss")
    turning = rec.t_s > 66.0
    x, y = rec.mag[turning, 0], rec.mag[turning, 1]
    design = np.column_stack([x, y, np.ones_like(x)])
    cx, cy, _ = np.linalg.lstsq(design, x * x + y * y, rcond=None)[0] / np.array([2.0, 2.0, 1.0])
    for sign, against in ((-1.0, True), (1.0, False)):
        read = dataclasses.replace(rec, mag=rec.mag * np.array([1.0, sign, 1.0]))
        cal = Calibration(offset=[cx, sign * cy, 0.0], matrix=np.eye(3), field_strength=0.3, units="gauss",
                          model="test")
        said = check_conventions(read, cal, expected_inclination_deg=66.4, refuse_gyro=True)
        unchecked = [w for w in said if "not checked" in w]
        assert len(unchecked) == 1
        assert any("turns against the gyro" in w for w in said) == against
        assert ("and agreed" in unchecked[0]) == (not against)
