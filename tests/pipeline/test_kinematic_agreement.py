"""``kinematic.gyro_agreement``'s blind spots, on simulation with known truth: a constant gyro bias (fitted over the
pairs and removed, up to ``GYRO_BIAS_MAX_RAD_S``), and the recordings it cannot judge (too little rotation, too few
gyro samples per pair), which calibrate now states instead of passing silently; and a gyro mirrored against the
magnetometer (referee L7), refused naming its columns."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from _support.gyro_sim import SWAP_XY, hand_held
from _support.shared_data import shared_data
from compasscal.cli.main import main
from compasscal.core.errors import InputError
from compasscal.heading.conventions import (GYRO_SHARE_MAX, GYRO_TURNED_MIN_DEG, check_conventions,
                                            gyro_disagreement, unexplained_gyro)
from compasscal.pipeline import kinematic, run_calibration
from compasscal.pipeline.choice import CHOICE_MIN_PAIR_STEPS

#: the +-20 deg tilt over 120 s: its field turns ~14 deg per 1-s pair, just above GYRO_TURNED_MIN_DEG (slow motion,
#: where a bias weighs most)
DURATION_S = 120.0
#: an RMS over the pairs of 120 s holds ~120 independent 1-s pairs (overlapping pairs share their noise): its
#: relative standard error is 1 / sqrt(2 * 120) = 0.065; three of them bound a share that is the same as without
#: the bias
SHARE_SAME = 1 + 3 / math.sqrt(2 * DURATION_S / kinematic.PAIR_INTERVAL_S)
#: a TUNING recording (benchmarks/real/manifest.toml)
BROAD_03 = "real/broad/broad_03_undisturbed_slow_rotation_C.csv"


def _biased(rec, bias_rad_s: float, seed: int):
    direction = np.random.default_rng(seed).normal(size=3)
    bias = bias_rad_s * direction / np.linalg.norm(direction)
    return dataclasses.replace(rec, gyro_rad_s=rec.gyro_rad_s + bias), bias


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_1_deg_s_gyro_bias_is_removed_and_a_mirror_still_caught(seed):
    """1 deg/s (a MEMS gyro's typical bias) on a slow tilt: as read it adds 37-61 % to the share (0.046-0.049 ->
    0.063-0.079); removed, the share is the unbiased one within its standard error, and no warning."""
    _, rec, b = hand_held(seed=seed, motion="tilt", duration_s=DURATION_S)
    clean = kinematic.gyro_agreement(rec, b)
    biased, bias = _biased(rec, math.radians(1.0), seed)
    figures = kinematic.gyro_agreement(biased, b)
    assert figures["turned_deg"] > GYRO_TURNED_MIN_DEG
    # the test can tell: as read (no removal) the share is beyond the bound
    assert figures["residual_as_read_deg"] / figures["turned_deg"] > SHARE_SAME * clean["share"]
    assert figures["share"] <= SHARE_SAME * clean["share"]
    # the fitted bias points the true way (its part about the vertical is the least observable on a tilt)
    fitted = np.asarray(figures["gyro_bias_rad_s"])
    assert fitted @ bias > 0.5 * bias @ bias
    assert gyro_disagreement(biased, b, figures) is None and unexplained_gyro(figures) is None
    # mx, my swapped with the same bias: still refused, naming the columns
    mirrored = kinematic.gyro_agreement(biased, b @ SWAP_XY.T)
    assert mirrored["share"] > 2 * GYRO_SHARE_MAX
    assert "--columns" in gyro_disagreement(biased, b @ SWAP_XY.T, mirrored)


def test_the_bias_removed_is_capped():
    """0.2 rad/s (reviewer2's worst) is removed only up to GYRO_BIAS_MAX_RAD_S, so that no bias passes for a wrong
    input (see the constant)."""
    _, rec, b = hand_held(motion="tilt", duration_s=DURATION_S)
    biased, _ = _biased(rec, 0.2, 0)
    figures = kinematic.gyro_agreement(biased, b)
    assert np.linalg.norm(figures["gyro_bias_rad_s"]) == pytest.approx(kinematic.GYRO_BIAS_MAX_RAD_S, rel=1e-9)


def test_a_steady_turn_with_the_wrong_gyro_units_is_still_refused():
    """The case a bias could most nearly imitate: a steady turn at omega (25 deg/s, 3000 deg in 120 s), the gyro
    read 57 times too small, whose rotation is about a constant -omega; the cap leaves a share of at least
    1 - cap / omega."""
    omega_rad_s = math.radians(3000.0 / DURATION_S)
    _, rec, b = hand_held(motion="turn", turn_deg=3000.0, wobble_deg=2.0, duration_s=DURATION_S)
    wrong = dataclasses.replace(rec, gyro_rad_s=np.radians(rec.gyro_rad_s))
    figures = kinematic.gyro_agreement(wrong, b)
    assert figures["turned_deg"] > GYRO_TURNED_MIN_DEG
    assert figures["share"] >= 1 - kinematic.GYRO_BIAS_MAX_RAD_S / omega_rad_s
    assert "--gyro-units rad/s" in gyro_disagreement(wrong, b, figures)


def _stated(notes) -> list[str]:
    return [n for n in notes if n.startswith("gyro against magnetometer") and "not checked" in n]


def test_too_little_rotation_is_stated_not_passed():
    """A full sphere turned slowly (1200 s: ~7 deg of field per 1-s pair) calibrates, and its warnings (the file's
    and the summary's) say the gyro check did not judge and why; the heading-rate check it falls back on ran."""
    from compasscal.report.summary import format_calibration
    _, rec, b = hand_held(n=6000, duration_s=1200.0)
    figures = kinematic.gyro_agreement(rec, b)
    assert figures["turned_deg"] < GYRO_TURNED_MIN_DEG and figures["pair_steps"] >= CHOICE_MIN_PAIR_STEPS
    cal = run_calibration(rec).calibration
    stated = _stated(cal.warnings)
    assert len(stated) == 1 and "not checked: too little rotation" in stated[0] and "heading-rate" in stated[0]
    assert stated[0] in cal.to_dict()["warnings"] and stated[0] in format_calibration(cal)
    # a recording that turns enough says nothing of the kind
    _, fast, b_fast = hand_held()
    assert not _stated(check_conventions(fast, field_body=b_fast, refuse_gyro=True))


def test_too_few_gyro_samples_per_pair_are_stated_not_passed():
    """A 1 Hz log (every 25th row of 25 Hz): one gyro step per 1-s pair."""
    _, rec, b = hand_held(duration_s=DURATION_S)
    rows = np.arange(0, len(rec), 25)
    sparse = rec.select(rows)
    stated = _stated(check_conventions(sparse, field_body=b[rows], refuse_gyro=True))
    assert len(stated) == 1 and "not checked: too few gyro samples per pair" in stated[0]
    # said only where the caller relies on it to refuse (calibrate); heading's advisory checks stay as they were
    assert not _stated(check_conventions(sparse, field_body=b[rows]))


@pytest.mark.parametrize("mirror, reading", [(SWAP_XY, "gy,gx,gz"), (np.diag([1.0, -1.0, 1.0]), "gx,-gy,gz")])
def test_a_mirrored_gyro_is_refused_naming_its_columns(mirror, reading):
    """Referee L7: gyro columns swapped were refused for the wrong reason (too little rotation). Read back by the
    mirror, the gyro explains the turning; no mounting of the magnetometer does, so in the sensor frame too."""
    _, rec, b = hand_held()
    bad = dataclasses.replace(rec, gyro_rad_s=rec.gyro_rad_s @ mirror.T)
    found = gyro_disagreement(bad, b)
    assert found is not None and f"gyro read as ({reading})" in found and "--columns" in found
    for sensor_frame in (False, True):
        with pytest.raises(InputError, match="the gyro's axes are mirrored"):
            check_conventions(bad, field_body=b, refuse_gyro=True, sensor_frame=sensor_frame)
    # the gyro as it should be read is not searched: nothing to mend
    assert gyro_disagreement(rec, b) is None


def test_broad_03_with_its_gyro_columns_swapped_is_refused_naming_them(tmp_path, capsys):
    """The TUNING recording broad_03 with gx, gy swapped: 60 deg of the 70 the field turns left, 2.7 deg read back.
    Named in the axes as read: --axes flu makes the swapped (gy, gx, gz) FRD's (gy, -gx, -gz), which the true FRD
    (gx, -gy, -gz) reads as (-gy, -gx, gz)."""
    out = tmp_path / "g.json"
    capsys.readouterr()
    rc = main(["calibrate", str(shared_data(BROAD_03)), "--units", "uT", "--axes", "flu", "--columns",
               "mx,my,mz,ax,ay,az,gy,gx,gz", "-o", str(out), "-q"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and not out.exists()
    assert len(err.splitlines()) == 1 and "(-gy,-gx,gz)" in err and "the gyro's axes are mirrored" in err
