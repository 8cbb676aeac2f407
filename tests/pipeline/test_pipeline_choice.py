"""auto's model choice and the identity check on one held-back criterion that ranks heading (issue 20): field
directions 1 s apart carried into one frame by the gyro (``pipeline.kinematic.pair_cost``), against simulated truth:
the true calibration scores the magnetometer's noise, a model that leaves soft iron out or a turned mounting scores
worse, the input as logged is kept where it is the truth, and without a gyro the choice is as before; and the
identity threshold on the two BROAD tuning trials it was set between, against their optical truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from _support.shared_data import shared_data
from compasscal.data.axes import remap
from compasscal.geometry.rotations import matrix_from_rotation_vector
from compasscal.io import read_recording
from compasscal.pipeline import kinematic, run_calibration
from compasscal.pipeline.identity import IDENTITY_HEADING_MIN_GAIN, held_back_rows
from compasscal.simulation import simulate

SCALES = np.diag([1.08, 0.95, 1.02])
#: symmetric soft iron coupling the axes: only the full model represents it
COUPLED = np.array([[1.0, 0.03, 0.0], [0.03, 1.0, 0.02], [0.0, 0.02, 1.0]])
FIELD_UT, NOISE_UT = 50.0, 0.3


def test_the_true_calibration_scores_the_magnetometer_noise():
    # 333 Hz: the gyro's midpoint integration error (0.5 deg at 67 Hz and 2.5 rad/s) is far below the noise
    sim = simulate(20_000, motion="sphere", duration_s=60.0, seed=0, noise_std=NOISE_UT, field_strength=FIELD_UT)
    frame = kinematic.gyro_frame(sim.recording, held_back_rows(20_000))
    assert frame is not None
    b = sim.truth.calibration().apply(sim.recording.mag)[frame.rows]
    # two readings, each with noise sigma / |B| rad in both directions across the field: RMS angle 2 sigma / |B|;
    # over ~5300 pairs the RMS has a relative standard error of ~1 %: 5 % is 5 of them
    expected = np.degrees(2 * NOISE_UT / FIELD_UT)
    assert kinematic.pair_cost(frame, b) == pytest.approx(expected, rel=0.05)
    # a 3 deg mounting rotation against the gyro is seen (it changes the field's direction as the sensor turns)
    turned = b @ matrix_from_rotation_vector(np.radians([0.0, 0.0, 3.0])).T
    assert kinematic.pair_cost(frame, turned) > 3 * expected


def test_no_pair_spans_a_gap_in_the_recording():
    sim = simulate(4000, motion="sphere", duration_s=60.0, seed=3)
    rec = sim.recording
    gap = rec.select(np.r_[0:1200, 1400:4000])   # 3 s missing inside a held-back block
    frame = kinematic.gyro_frame(gap, held_back_rows(len(gap)))
    assert frame is not None
    t = gap.t_s[frame.rows]
    span = t[frame.second] - t[frame.first]
    assert np.allclose(span, span[0]) and span[0] < 1.1 * kinematic.PAIR_INTERVAL_S
    b = sim.truth.calibration().apply(gap.mag)[frame.rows]
    assert kinematic.pair_cost(frame, b) < 1.5   # not the 3 s of rotation a spanning pair would miss


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("distortion, right", [(SCALES, ("axis", "full")), (COUPLED, ("full",))])
def test_the_model_that_represents_the_soft_iron_is_chosen(seed, distortion, right):
    sim = simulate(4000, motion="sphere", duration_s=60.0, distortion=distortion, seed=seed)
    rec = replace(sim.recording, accel_mps2=None)
    cal = run_calibration(rec).calibration
    choice = cal.quality["model_choice"]
    assert choice["criterion"] == "held-back heading" and cal.model in right, choice
    costs = choice["heading_cost_deg"]
    # the right model scores the noise floor (0.86 deg here: 0.69 of noise, the rest the gyro's integration at
    # 67 Hz); a 3 % coupling left out turns the field's directions by ~1-2 deg, so a sphere or axis fit is worse
    assert costs[str(cal.model)] == min(costs.values()) and len(costs) >= 2
    assert costs[str(cal.model)] < 1.0
    for wrong in set(costs) - set(right):
        assert costs[wrong] > 2 * costs[str(cal.model)]


def test_an_input_already_calibrated_is_kept_on_the_heading_criterion_and_a_raw_one_is_not():
    sim = simulate(4000, motion="sphere", duration_s=60.0, seed=34)
    rec = sim.recording
    calibrated = replace(rec, mag=sim.truth.calibration().apply(rec.mag))
    check = run_calibration(calibrated).calibration.quality["identity_check"]
    assert check["criterion"] == "held-back heading" and check["threshold"] == IDENTITY_HEADING_MIN_GAIN
    # the truth as logged scores the noise floor, and a fit of it cannot do better than the noise lets it
    assert check["heading_cost_identity_deg"] < 1.0
    assert abs(check["heading_gain"]) < 0.05
    raw = run_calibration(rec).calibration
    assert raw.model != "identity" and raw.quality["identity_check"]["heading_gain"] > 0.9


def test_without_a_gyro_the_choice_is_as_before():
    sim = simulate(2000, motion="sphere", distortion=SCALES, seed=2, with_gyro=False)
    cal = run_calibration(replace(sim.recording, accel_mps2=None)).calibration
    assert cal.quality["model_choice"]["criterion"] == "full-accel first, then BIC"
    assert cal.quality["identity_check"]["criterion"] == "field scatter"


# ---------------------------------------------------------------------------------------------------- tuning trials
def _tuning_case(trial: str):
    """bench_real's case of a BROAD tuning trial (fit on the first 60 %, scored on the last 40 %) and its scoring."""
    import sys
    from pathlib import Path
    path = shared_data(f"real/broad/{trial}.csv")   # skip (fail under CI) without ../shared/data
    # the benchmark reads its manifest with tomllib (Python 3.11): .ci/run's Python 3.10 phase runs the core tests,
    # and this one runs in its 3.11 phase with the benchmarks
    pytest.importorskip("tomllib", reason="the real-data benchmark needs Python 3.11 (tomllib); run under 3.11")
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks" / "real"))
    import bench_real
    import scoring
    assert scoring.set_of(trial.split("_undisturbed")[0].split("_disturbed")[0], scoring.load_manifest()) == "tuning"
    rec = remap(read_recording(path, units="uT"), "flu")
    ref = np.genfromtxt(path.with_suffix(".ref.csv"), delimiter=",", names=True)
    q = np.column_stack([ref["qw"], ref["qx"], ref["qy"], ref["qz"]])
    return bench_real.optical_case(trial, rec, q, np.ones(len(rec), dtype=bool)), scoring


@pytest.mark.parametrize("trial, keep", [("broad_01_undisturbed_slow_rotation_A", True),
                                         ("broad_31_disturbed_stationary_magnet_D", False)])
def test_on_the_tuning_trials_the_identity_threshold_keeps_the_input_where_its_heading_is_better(trial, keep,
                                                                                                  monkeypatch):
    # IDENTITY_HEADING_MIN_GAIN was set between these two (benchmarks/real/manifest.toml's tuning set): the optical
    # truth of the held-back 40 % says which of the input and the fit auto weighed has the better heading. The check
    # apart from the acceptance: broad_01's input kept as it stands states 2.83 deg from its own misfit, above the
    # default --max-heading-error (core.limits), and is refused on it
    from compasscal.pipeline import refusal
    monkeypatch.setattr(refusal, "check_stated", lambda *args: None)
    case, scoring = _tuning_case(trial)
    cal = run_calibration(case.fit).calibration
    check = cal.quality["identity_check"]
    assert check["criterion"] == "held-back heading"
    assert check["keep_input"] == keep == (cal.model == "identity")
    assert (check["heading_gain"] > IDENTITY_HEADING_MIN_GAIN) != keep
    chosen = cal.quality["model_choice"]["chosen"]
    # the weighed fit's heading, whatever its own prediction (broad_01's sphere fit states 4.9 deg of residual
    # structure for 2.05 realised, and the default limit refuses it)
    weighed = cal if not keep else run_calibration(case.fit, model=chosen, max_heading_error_deg=90.0).calibration
    fitted, logged = (scoring.score(case, c)["rms"] for c in (weighed, scoring.identity(case.fit)))
    assert (logged < fitted) == keep, (chosen, fitted, logged)


def test_a_sample_of_blocks_shorter_than_a_pair_is_told_once_and_never_integrated(monkeypatch):
    # a long fast recording's representative sample (blocks of 250 consecutive samples at 1.7 kHz: 0.15 s, shorter
    # than a 1 s pair) has no held-back pair: the gyro frame says so before any rotation is integrated, and the
    # choice asks for it once, not once per model and check (issue 23: 6 integrations of the held-back rows before)
    from compasscal.pipeline import choice
    from compasscal.pipeline.represent import representative_rows

    sim = simulate(200_000, motion="sphere", seed=2, noise_std=NOISE_UT, field_strength=FIELD_UT)
    sample = sim.recording.select(representative_rows(200_000, samples=25_000, block=250, above=0))
    made, integrated = [], []
    real_frame, real_product = kinematic.gyro_frame, kinematic._cumulative_product
    monkeypatch.setattr(kinematic, "gyro_frame", lambda *a, **k: made.append(1) or real_frame(*a, **k))
    monkeypatch.setattr(kinematic, "_cumulative_product", lambda s: integrated.append(1) or real_product(s))
    made_choice = choice.Choice("full", {})
    assert all(np.isnan(choice.held_back_cost(made_choice, sample, None)) for _ in range(3))
    assert made == [1] and integrated == []
    # where a pair fits in a block, the frame is made (and integrated) as before
    made.clear()
    whole = choice.Choice("full", {})
    assert np.isfinite(choice.held_back_cost(whole, sim.recording, None)) and made == [1] and integrated
