"""apply and heading with another sensor's calibration: the median magnitude can pass the 0.5-2 F check (the
cave-survey fixture's calibration on broad_02 calibrates to 1.43 F) while |b| scatters 35 % of F against the 0.28 %
the calibration recorded: one shared check (``Calibration.scatter_warning``) warns in both. The fixture applied to
its own shots, and a simulated sensor's calibration applied to its held-back readings, are not warned about.

magcal_fixture_ab is a tuning recording (benchmarks/real/manifest.toml); broad_02 judges, and only the wrong-sensor
case is asked of it here (the limit was set on the tuning recordings: data/calibration.SCATTER_RATIO_LIMIT)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.data.calibration import (SCATTER_FLOOR_PCT, SCATTER_RATIO_LIMIT, SCATTER_SAMPLING_SIGMAS,
                                         Calibration)
from _support.shared_data import shared_data

OTHER_SENSOR = "likely another sensor's"


@pytest.fixture(scope="module")
def fixture_cal(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("other_sensor")
    cal = tmp / "ab.cal.json"
    assert main(["calibrate", str(shared_data("real/magcal_fixture_ab.csv")), "-o", str(cal), "-q"]) == 0
    return cal


def test_apply_warns_on_another_sensors_recording(fixture_cal, tmp_path):
    out = tmp_path / "x.csv"
    with pytest.warns(UserWarning, match=OTHER_SENSOR) as caught:
        assert main(["apply", str(fixture_cal), str(shared_data("real/broad_02_undisturbed_slow_rotation_B.csv")),
                     "-o", str(out)]) == 0
    text = next(str(w.message) for w in caught if OTHER_SENSOR in str(w.message))
    applied_pct = float(text.split("scatters ")[1].split(" %")[0])
    assert applied_pct > 10 * Calibration.load(fixture_cal).quality.field_scatter_pct   # 35 % against 0.28 %
    assert out.exists()   # a warning, not a refusal: the readings may be a disturbed recording of this sensor


def test_apply_to_its_own_recording_does_not_warn(fixture_cal, tmp_path, recwarn):
    assert main(["apply", str(fixture_cal), str(shared_data("real/magcal_fixture_ab.csv")),
                 "-o", str(tmp_path / "y.csv")]) == 0
    assert not [w for w in recwarn if OTHER_SENSOR in str(w.message)]


def test_heading_gives_the_same_warning(fixture_cal, capsys):
    assert main(["heading", "--cal", str(fixture_cal),
                 str(shared_data("real/broad_02_undisturbed_slow_rotation_B.csv"))]) == 0
    assert OTHER_SENSOR in capsys.readouterr().out


def _sphere_readings(n: int, noise_ut: float, rng) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return 50.0 * v / np.linalg.norm(v, axis=1, keepdims=True) + rng.normal(scale=noise_ut, size=(n, 3))


def test_limit_follows_the_recorded_scatter_and_its_sampling_spread():
    """Identity calibration recording 0.5 % over 200 dof: the limit is 5 x 0.5 % x (1 + 3/sqrt(400)) = 2.875 %
    (above the 1 % floor); readings scattering 2 % pass, 4 % warn."""
    rng = np.random.default_rng(7)
    dof = 200
    cal = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="full",
                      quality={"field_scatter_pct": 0.5, "residual_dof": dof})
    limit = SCATTER_RATIO_LIMIT * 0.5 * (1 + SCATTER_SAMPLING_SIGMAS / math.sqrt(2 * dof))
    assert limit > SCATTER_FLOOR_PCT
    # radial noise of sigma s per axis scatters |b| by about s: 2 % and 4 % of 50 uT
    assert cal.scatter_warning(_sphere_readings(20000, 0.02 * 50.0, rng)) is None
    warned = cal.scatter_warning(_sphere_readings(20000, 0.04 * 50.0, rng))
    assert warned and f"more than {limit:.3g} %" in warned
    # a very clean fit (0.01 %, simulated) is not warned about on readings that scatter under the 1 % floor
    clean = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="full",
                        quality={"field_scatter_pct": 0.01, "residual_dof": dof})
    assert clean.scatter_warning(_sphere_readings(20000, 0.008 * 50.0, rng)) is None
    # a file that records no scatter (an old or hand-written one) is not judged
    bare = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="full")
    assert bare.scatter_warning(_sphere_readings(2000, 0.2 * 50.0, rng)) is None
