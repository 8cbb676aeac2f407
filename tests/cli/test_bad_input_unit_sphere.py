"""Readings a power of ten off their stated unit that the magnitude check passes (``data.unit_factor``): with a hard
iron about the size of the field, uT read as mgauss calibrate to about -W o, within the ratio check's 0.5-2 F.
They turn on a sphere a tenth of the field's: refused by apply and heading (exit 2, one line naming the unit that
fits, nothing written); the right unit still writes. Legitimate recordings (another site's field, disturbed, a
level turn at high dip, a sensor at rest) are never refused.

The scope, stated: it catches well-spread spheres (directions over an evenly filled cap of ~49 deg half-angle or
more: static-shot sets such as magcal_fixture_ab of the tuning set), not real hand-held recordings (reviewer3: the
BROAD trials read in mgauss, 0 of 15 refused); those pass with the magnitude check alone, and no test here claims
otherwise. The radius's "3 standard errors" is not a valid test on serially correlated readings; the shell tests
decide (module docstring of ``data.unit_factor``)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.data.calibration import Calibration
from compasscal.data.unit_factor import misread_unit
from _support.cli_errors import one_line
from _support.shared_data import shared_data

FIELD_UT = 50.0


@pytest.fixture(scope="module")
def fixture_ab(tmp_path_factory):
    """magcal_fixture_ab (tuning set): 24 shots in uT with a hard iron 1.5x the field, and calibrate's fit of it."""
    rec = shared_data("real/magcal_fixture_ab.csv")
    cal = tmp_path_factory.mktemp("unit_sphere") / "cal.json"
    assert main(["calibrate", str(rec), "--units", "uT", "-o", str(cal), "-q"]) == 0
    return rec, cal


@pytest.mark.parametrize("command", ["apply", "heading"])
def test_ut_read_as_mgauss_is_refused_on_a_real_recording(fixture_ab, command, capsys, tmp_path):
    rec, cal = fixture_ab
    calibration = Calibration.load(cal)
    ratio = np.median(np.linalg.norm(calibration.apply(np.loadtxt(rec, delimiter=",", skiprows=1, usecols=(1, 2, 3)) * 0.1),
                                     axis=1)) / calibration.field_strength
    assert 0.5 < ratio < 2.0   # the case: the magnitude check alone passes it (ratio 1.3)
    out = tmp_path / "out.csv"
    argv = {"apply": ["apply", str(cal), str(rec)], "heading": ["heading", str(rec), "--cal", str(cal)]}[command]
    capsys.readouterr()
    assert main(argv + ["--units", "mgauss", "-o", str(out)]) == 2
    one_line(capsys, "far outside any field on Earth", "not in mgauss", "pass --units uT")
    assert not out.exists()
    assert main(argv + ["--units", "uT", "-o", str(out)]) == 0
    assert out.exists()


def _sensor(rng, hard_iron):
    """A calibration (W near I, |W o| = hard_iron F) and the raw reading of a field b: o + W^-1 b."""
    w = np.eye(3) + rng.normal(0.0, 0.05, (3, 3))
    w = (w + w.T) / 2.0
    o = rng.normal(size=3)
    o *= hard_iron * FIELD_UT / np.linalg.norm(w @ o)
    cal = Calibration(offset=o, matrix=w, field_strength=FIELD_UT, units="uT", model="full",
                      quality={"field_scatter_pct": 1.0})
    return cal, (lambda b: o + np.linalg.solve(w, b.T).T)


def _fields(rng, motion, n=300, dip=60.0, strength=FIELD_UT, wobble_deg=0.0, disturbance=0.0, noise=0.25):
    """Field vectors in the sensor frame: over the sphere, a level turn (wobbling), or at rest; per-sample
    magnitude disturbance (relative std) and noise (uT per axis)."""
    from scipy.spatial.transform import Rotation

    north = strength * np.array([np.cos(np.radians(dip)), 0.0, np.sin(np.radians(dip))])
    if motion == "sphere":
        turn = Rotation.random(n, random_state=int(rng.integers(1 << 30)))
    else:
        yaw = rng.uniform(0, 360, n) if motion == "turn" else np.full(n, rng.uniform(0, 360))
        turn = Rotation.from_euler("zyx", np.c_[yaw, rng.normal(0, wobble_deg, (n, 2))], degrees=True)
    b = turn.inv().apply(north) * (1.0 + rng.normal(0.0, disturbance, (n, 1)))
    return b + rng.normal(0.0, noise, b.shape)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("hard_iron", [0.8, 1.2, 1.8])
def test_readings_ten_times_small_are_named_on_simulated_sensors(seed, hard_iron):
    rng = np.random.default_rng(seed)
    cal, raw = _sensor(rng, hard_iron)
    x = raw(_fields(rng, "sphere"))
    calibrated = cal.apply(x * 0.1)   # uT given as mgauss
    ratio = np.median(np.linalg.norm(calibrated, axis=1)) / FIELD_UT
    assert 0.5 < ratio < 2.0          # the magnitude check passes every one of these
    reason = misread_unit(cal, calibrated, "mgauss")
    assert reason is not None and "pass --units uT" in reason
    assert misread_unit(cal, cal.apply(x), "uT") is None


# a grid of legitimate recordings in the right unit: another site's field (0.4-1.3x the calibration's), disturbed
# samples (3 %, 10 %), a level turn at 85-88 deg dip (a ring of a few uT: a sphere of the ring's radius fits it), a
# wobbling or resting sensor (a patch or a cloud of noise)
LEGITIMATE = list(itertools.product([0.0, 1.0, 2.0], [0.4, 0.8, 1.3], [0.0, 0.03, 0.1],
                                    [("sphere", 60.0, 0.0), ("turn", 85.0, 0.0), ("turn", 88.0, 1.0),
                                     ("turn", 60.0, 3.0), ("rest", 60.0, 0.0)]))


@pytest.mark.parametrize("hard_iron,site,disturbance,motion", LEGITIMATE)
def test_no_legitimate_recording_is_refused(hard_iron, site, disturbance, motion):
    rng = np.random.default_rng(7)
    cal, raw = _sensor(rng, hard_iron)
    kind, dip, wobble = motion
    for noise in (0.1, 0.5):
        b = _fields(rng, kind, dip=dip, strength=site * FIELD_UT, wobble_deg=wobble, disturbance=disturbance,
                    noise=noise)
        assert misread_unit(cal, cal.apply(raw(b)), "uT") is None


@pytest.mark.parametrize("name,units", [("broad/broad_03_undisturbed_slow_rotation_C.csv", "uT"),
                                        ("ckexplorer_acc_mag_log.csv", "gauss")])
def test_real_tuning_recordings_in_their_unit_are_not_refused(name, units, tmp_path, capsys):
    rec = shared_data(f"real/{name}")
    cal, out = tmp_path / "cal.json", tmp_path / "applied.csv"
    assert main(["calibrate", str(rec), "--units", units, "-o", str(cal), "-q"]) == 0
    assert main(["apply", str(cal), str(rec), "--units", units, "-o", str(out)]) == 0


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("half_angle_deg,refused", [(40.0, False), (60.0, True)])
def test_the_check_sees_only_a_wide_cap(seed, half_angle_deg, refused):
    """The scope the docstring states: readings on a sphere a tenth of the field's (5 uT; read 10x too small) are
    named only when their directions fill an evenly filled cap of ~49 deg half-angle or more (a spread
    (2 - c - c^2) / 6 >= 0.15: 0.11 at 40 deg, 0.21 at 60 deg); a narrower cap, as most hand-held recordings
    fill, passes unseen. Noise 0.5 % of the radius, 3000 readings."""
    rng = np.random.default_rng(seed)
    n, radius = 3000, 0.1 * FIELD_UT
    cos_polar = rng.uniform(np.cos(np.radians(half_angle_deg)), 1.0, n)
    azimuth = rng.uniform(0.0, 2.0 * np.pi, n)
    sin_polar = np.sqrt(1.0 - cos_polar ** 2)
    directions = np.column_stack([sin_polar * np.cos(azimuth), sin_polar * np.sin(azimuth), cos_polar])
    centre = np.array([-30.0, 20.0, -25.0])
    points = centre + radius * directions + rng.normal(0.0, 0.005 * radius, (n, 3))
    cal = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=FIELD_UT, units="uT", model="full",
                      quality={})
    assert (misread_unit(cal, points, "uT") is not None) == refused
