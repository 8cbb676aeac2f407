"""A stretch recorded in another field (the sensor rested near steel) is named in the refusal, with what to do
(``pipeline.segments``): broad_01's whole file (tuning) rests at its start and end in one pose reading |field| ~6 %
below what the same sensor directions read while it turns, and was refused as "record again" only."""

import re
from dataclasses import replace

import numpy as np
import pytest

from compasscal import run_calibration
from compasscal.core.errors import FitRefused
from compasscal.pipeline import segments
from compasscal.quality import figures as quality
from compasscal.simulation.sensor import simulate

NOISE_UT, F_UT, RATE_HZ, MOVE_S, REST_S = 0.3, 50.0, 25.0, 300.0, 30.0
#: the rest's field strength, a share of the file's (broad_01's rests: 6.2-6.4 % below)
REST_SHARE = 0.94


def _rested(seed: int, rest_share: float):
    """A simulated sphere motion with its true calibration applied (the input is the truth), and REST_S s of rest
    before and after it in the pose of the motion's most visited field direction (so that other visits show what
    that direction reads), its field ``rest_share`` of the motion's: (recording, rest rows)."""
    sim = simulate(int(MOVE_S * RATE_HZ), motion="sphere", noise_std=NOISE_UT, field_strength=F_UT,
                   duration_s=MOVE_S, seed=seed)
    rec = replace(sim.recording, mag=sim.truth.calibration().apply(sim.recording.mag))
    cell = quality.cell_index(sim.field_body)
    k = int(np.flatnonzero(cell == np.bincount(cell).argmax())[0])
    rng = np.random.default_rng(seed + 1)
    m = int(REST_S * RATE_HZ)

    def rest() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (rest_share * sim.field_body[k] + rng.normal(scale=NOISE_UT, size=(m, 3)),
                rec.accel_mps2[k] + rng.normal(scale=0.02, size=(m, 3)), rng.normal(scale=0.002, size=(m, 3)))
    (m0, a0, g0), (m1, a1, g1) = rest(), rest()
    n = len(rec) + 2 * m
    out = replace(rec, mag=np.vstack([m0, rec.mag, m1]), accel_mps2=np.vstack([a0, rec.accel_mps2, a1]),
                  gyro_rad_s=np.vstack([g0, rec.gyro_rad_s, g1]), t_s=np.arange(n) / RATE_HZ,
                  reference_heading_deg=None)
    resting = np.zeros(n, dtype=bool)
    resting[:m] = resting[-m:] = True
    return out, resting


@pytest.mark.parametrize("seed", [3, 4])
def test_rests_in_another_field_are_found_where_they_are(seed):
    rec, resting = _rested(seed, REST_SHARE)
    found = segments.other_field_stretches(rec.mag, rec.t_s, F_UT)
    assert len(found) == 2
    # the stretches are the rests, to a window (1 s) at each end: the first window of the motion may share the
    # rest's cell
    window = 1.0
    t = rec.t_s
    for s, (lo, hi) in zip(found, ((t[0], t[resting][:len(t[resting]) // 2][-1]), (t[~resting][-1], t[-1]))):
        assert s["start_s"] == pytest.approx(lo, abs=window + 1 / RATE_HZ)
        assert s["end_s"] == pytest.approx(hi, abs=window + 1 / RATE_HZ)
        # departure: the rest's mean (noise / sqrt(750 rows), negligible) less the median of the other visits of
        # its cell, each a 1-s mean of ~25 rows: 4 sigma of one, sigma = noise / F / sqrt(25)
        assert s["departure_pct"] == pytest.approx(100 * (REST_SHARE - 1), abs=4 * 100 * NOISE_UT / F_UT / 5)


@pytest.mark.parametrize("seed", [3, 4])
def test_rests_in_the_same_field_are_not_named(seed):
    rec, _ = _rested(seed, 1.0)
    assert segments.other_field_stretches(rec.mag, rec.t_s, F_UT) == []


def test_the_refusal_names_the_stretches_and_what_to_do():
    """Refused at a limit below what this recording reaches (its fits state ~2 deg: the rests' misfit), in the check
    of the stated figure: it names both rests, to the second, and says to calibrate without them."""
    rec, _ = _rested(3, REST_SHARE)
    with pytest.raises(FitRefused) as refused:
        run_calibration(rec, max_heading_error_deg=1.0)
    text = str(refused.value)
    end = f"{MOVE_S + 2 * REST_S:.0f}"
    assert f"t 0-{REST_S:.0f} s" in text and f"-{end} s" in text and "calibrate without those rows" in text, text
    # and what to keep: the motion between the rests, to a window (1 s) and the rounding inwards at each end
    keep = re.search(r"keep t (\d+)-(\d+) s", text)
    assert keep, text
    assert abs(int(keep.group(1)) - REST_S) <= 2 and abs(int(keep.group(2)) - (REST_S + MOVE_S)) <= 2, text


def test_the_longest_span_between_stretches_is_kept():
    stretches = [{"start_s": 0.0, "end_s": 37.0}, {"start_s": 157.0, "end_s": 199.0}]
    assert segments.longest_between(stretches, 0.0, 199.0) == (37.0, 157.0)
    assert segments.longest_between([{"start_s": 20.0, "end_s": 150.0}], 0.0, 199.0) == (150.0, 199.0)


def test_without_time_stamps_or_finite_rows_nothing_is_named():
    rec, _ = _rested(3, REST_SHARE)
    assert segments.other_field_stretches(rec.mag, None, F_UT) == []
    assert segments.other_field_stretches(np.full_like(rec.mag, np.nan), rec.t_s, F_UT) == []
    refused = FitRefused("refused")
    assert segments.named_in(refused, []) is refused
