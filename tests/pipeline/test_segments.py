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


def test_keep_says_its_share_of_the_file_and_never_keeps_a_minority():
    """Reviewer (segfix 4): with three stretches the longest span between them may be a small part of the file."""
    two = [{"start_s": 0.0, "end_s": 37.0}, {"start_s": 157.0, "end_s": 199.0}]
    assert segments.keep_text(two, np.array([0.0, np.inf, 199.0])) == "e.g. keep t 37-157 s, 60 % of the file"
    three = [{"start_s": 0.0, "end_s": 10.0}, {"start_s": 40.0, "end_s": 50.0}, {"start_s": 80.0, "end_s": 100.0}]
    text = segments.keep_text(three, np.linspace(0.0, 100.0, 101))
    assert text.startswith("each of them") and "t 10-40 s, holds only 30 % of the file" in text, text


def test_without_time_stamps_or_finite_rows_nothing_is_named():
    rec, _ = _rested(3, REST_SHARE)
    assert segments.other_field_stretches(rec.mag, None, F_UT) == []
    assert segments.other_field_stretches(np.full_like(rec.mag, np.nan), rec.t_s, F_UT) == []
    refused = FitRefused("refused")
    assert segments.named_in(refused, rec.mag, None, F_UT, {"level": 5.0, "from_input_misfit": 5.0}) is refused


def test_a_non_finite_time_stamp_is_no_edge_of_the_file():
    """Reviewer (segfix 1): one t = inf made named_in's "keep" span end at inf (OverflowError, a traceback)."""
    rec, _ = _rested(3, REST_SHARE)
    t = rec.t_s.copy()
    t[len(t) // 2] = np.inf
    with pytest.raises(FitRefused) as refused:
        run_calibration(replace(rec, t_s=t), max_heading_error_deg=1.0)
    keep = re.search(r"keep t (\d+)-(\d+) s", str(refused.value))
    assert keep and abs(int(keep.group(2)) - (REST_S + MOVE_S)) <= 2, str(refused.value)


#: a prediction whose misfit part is all of it, and one where the parameters dominate (too few orientations)
MISFIT_PRED = {"level": 5.0, "from_residual_beyond_noise": 5.0}
PARAMETER_PRED = {"level": 5.0, "level_from_parameters": 4.8, "from_residual_beyond_noise": 1.4}


def test_a_refusal_the_stretches_do_not_explain_is_not_handed_a_cut():
    """A "rotate through more orientations" refusal whose figure is the parameters' (misfit 1.4 of 5 deg) keeps its
    own advice alone, although the rests are found; where the misfit is the figure the cut is named, said to come
    first, with what share of the misfit the rows carry."""
    rec, _ = _rested(3, REST_SHARE)
    refused = FitRefused("the data determine the full calibration too poorly: ...; rotate the sensor through more "
                         "orientations")
    assert segments.other_field_stretches(rec.mag, rec.t_s, F_UT)
    assert segments.named_in(refused, rec.mag, rec.t_s, F_UT, PARAMETER_PRED) is refused
    text = str(segments.named_in(refused, rec.mag, rec.t_s, F_UT, MISFIT_PRED))
    assert "Before any of that" in text and "calibrate without those rows first" in text, text
    share = segments.misfit_share(rec.mag, rec.t_s, F_UT, segments.other_field_stretches(rec.mag, rec.t_s, F_UT))
    assert f"they carry {100 * share:.0f} % of its squared" in text and share > 0.5, text
    assert "compasscal extract" not in text
    assert "write the log as CSV with compasscal extract" in str(
        segments.named_in(refused, rec.mag, rec.t_s, F_UT, MISFIT_PRED, "ulog"))


def test_stretches_of_few_rows_are_not_named():
    """A time column that is a sample index (ckexplorer's t) reads as 1 Hz: every 25th row of the rested file makes
    its 30-s rests 30 rows, below SEGMENT_MIN_ROWS, which are found without that minimum."""
    rec, _ = _rested(3, REST_SHARE)
    mag, t = rec.mag[::25], rec.t_s[::25]
    assert segments.other_field_stretches(mag, t, F_UT) == []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(segments, "SEGMENT_MIN_ROWS", 0)
        assert len(segments.other_field_stretches(mag, t, F_UT)) == 2


def _refusal_of(capsys, out, path, *args) -> str:
    """calibrate's refusal (exit 3) of ``path``, as printed."""
    from compasscal.cli.main import main
    try:
        code = main(["calibrate", str(path), *args, "-q", "-o", str(out)])
    except SystemExit as done:
        code = done.code
    assert code == 3 and not out.exists()
    return capsys.readouterr().err


@pytest.mark.filterwarnings("ignore")
def test_on_broad_01_tuning_the_rests_are_named_with_what_the_cut_keeps(capsys, tmp_path):
    """SEGMENT_SIGMAS and MATERIAL_DROP were set on the tuning recordings (benchmarks/real/manifest.toml): broad_01's
    rests (6.4-7.2 sigma) carry most of its stated misfit (60 % of the squared |field| misfit as it stands)."""
    from _support.shared_data import shared_data
    broad = shared_data("real/broad/broad_01_undisturbed_slow_rotation_A.csv")
    text = _refusal_of(capsys, tmp_path / "b.json", broad, "--axes", "flu", "--units", "uT", "--max-heading-error", "3")
    assert "t 0-37 s" in text and "t 157-199 s" in text and "keep t 37-157 s, 60 % of the file" in text, text


@pytest.mark.filterwarnings("ignore")
def test_on_ckexplorer_tuning_short_stretches_that_do_not_explain_the_misfit_are_not_named(capsys, tmp_path):
    """ckexplorer's five 10-36-row stretches at 4.1-4.6 sigma (its t a sample index) moved its 0.665 deg to 0.656
    when cut: its "more orientations" refusal is not handed a cut, nor a "keep" of 41 % of the file."""
    from _support.shared_data import shared_data
    ck = shared_data("real/ckexplorer_acc_mag_log.csv")
    text = _refusal_of(capsys, tmp_path / "c.json", ck, "--max-heading-error", "0.6")
    assert "too poorly" in text and "another |field|" not in text and "keep t" not in text, text
