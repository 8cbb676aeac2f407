"""A sphere or axis fit asked for by name (``--model sphere|axis``) is judged as auto judges the same model (issue 20):
beside the richer fits auto makes on the same samples, with the same misfit, coverage gate and iron bound
(``judge.add_unresolved_iron``), on every row and on a long recording's representative sample. Against simulated
truth: tilt-limited recordings (tilt <= 15 deg: the full fit's coverage 18-22 %, below the 25 % it needs) with
+-1 % and +-2 % symmetric soft iron, and short arcs of a 2000-sample rotation interpolated to a long recording."""

import numpy as np
import pytest

from compasscal import run_calibration
from compasscal.core.errors import FitRefused
from compasscal.data.recording import Recording
from compasscal.pipeline import refusal, represent, run
from compasscal.simulation.sensor import simulate

from test_prediction_sparse import _simulation, worst_level_error_deg

SEEDS = range(8)


def _tilted(seed: int, soft_iron: float, with_accel: bool = False):
    sim = simulate(1000, motion="tilt", max_tilt_deg=15.0, soft_iron=soft_iron, nonorthogonality_deg=0.0, seed=seed)
    r = sim.recording
    return sim, (r if with_accel else Recording(mag=r.mag, units=r.units, t_s=r.t_s, source=r.source))


def _verdicts(rec: Recording, model: str, monkeypatch) -> dict:
    """The candidates' verdicts of a run asked for ``model`` (those the refusal is made of where none is usable)."""
    seen: dict = {}
    no_model = refusal.no_model

    def spy(model, order, verdicts, *args):
        seen.update(verdicts)
        return no_model(model, order, verdicts, *args)
    monkeypatch.setattr(refusal, "no_model", spy)
    try:
        seen.update(run._fit_pass(rec, model, None, True, 2.5, None).verdicts)
    except FitRefused:
        pass
    return seen


@pytest.mark.parametrize("with_accel", [False, True])
def test_a_model_asked_for_by_name_gets_the_verdict_auto_gives_it(monkeypatch, with_accel):
    # seed 4: by name, the sphere and the axis fit were accepted stating 0.15 and 0.13 deg (misfit only) for 1.00 and
    # 1.03 realised; in auto the full fit (refused for its coverage, 22 % < 25 %) bounds what they leave out: by name
    # now the same verdict, with the same bound (the sphere refused for it, the axis fit stating 0.84 deg)
    _, rec = _tilted(4, 0.01, with_accel)
    auto = _verdicts(rec, "auto", monkeypatch)
    for name in ("sphere", "axis"):
        by_name = _verdicts(rec, name, monkeypatch)[name]
        assert by_name.problems == auto[name].problems
        pred = by_name.quality["predicted_heading_error_deg"]
        assert pred == pytest.approx(auto[name].quality["predicted_heading_error_deg"])
        assert pred["iron_reference_model"] == "full"
    # without an accelerometer the dip is not measured and the iron bound is judged at the assumed span's upper end
    # (75 deg: the axis fit 3.66 deg), where with it the axis fit is accepted (0.84 deg at the measured dip)
    assert not auto["sphere"].usable and (auto["axis"].usable if with_accel else "iron" in auto["axis"].problems[0])


def test_by_name_fits_on_tilt_limited_recordings_state_what_they_realise():
    """Every accepted sphere and axis fit asked for by name: worst level heading error against the truth <= 2x the
    predicted level figure on >= 80 %, never above 5x (issue 20's target (c)). Before, 20 of these 32 runs were
    accepted, 4 of them within 2x, 7 above 5x (up to 8.2x: an axis fit stating 0.13 deg for 1.03 realised); now 9,
    all within 2x (up to 1.5x)."""
    ratios = []
    for soft_iron in (0.01, 0.02):
        for seed in SEEDS:
            sim, rec = _tilted(seed, soft_iron)
            for model in ("sphere", "axis"):
                try:
                    # no accelerometer: figures at the assumed dip span's upper end (75 deg, where the site's is
                    # 60), which refuses most at 2.5 deg; at 5 enough are accepted to judge what they state
                    cal = run_calibration(rec, model=model, max_heading_error_deg=5.0).calibration
                except FitRefused as exc:
                    assert any(w in str(exc) for w in ("coverage", "too poorly", "cannot represent")), str(exc)
                    continue
                assert cal.quality.prediction.extra.get("iron_reference_model") == "full"
                ratios.append(worst_level_error_deg(cal, sim, 50.0, 60.0) / cal.quality.prediction.level)
    ratios = np.array(ratios)
    assert ratios.size >= 6, f"only {ratios.size} fits accepted: nothing judged"
    assert np.mean(ratios <= 2.0) >= 0.8, np.sort(ratios)
    assert np.max(ratios) <= 5.0, np.sort(ratios)


def _long_arc(kind: str, seed: int, n_arc: int, rows: int = 20_000):
    """The first ``n_arc`` samples of a full rotation, linearly interpolated to ``rows`` (a slow, dense log)."""
    sim, F, dip = _simulation(kind, seed)
    at = np.linspace(0.0, n_arc - 1.0, rows)
    mag = np.column_stack([np.interp(at, np.arange(n_arc), sim.recording.mag[:n_arc, k]) for k in range(3)])
    return sim, F, dip, Recording(mag=mag, units=sim.recording.units, t_s=0.06 * at)


@pytest.mark.parametrize("kind, seed, n_arc", [("mild", 0, 60), ("paper", 2, 60), ("mild", 1, 100)])
def test_a_long_recording_by_name_is_bounded_on_its_sample_and_on_every_row(monkeypatch, kind, seed, n_arc):
    # the representative-sample path (pipeline.represent) taken at 20,000 rows: the chosen model fitted on every row
    # is bounded by the richer fits judged on the sample, a by-name run's included. Before, the mild arc's sphere
    # stated 0.41 deg for 3.81 realised (9.2x), the paper arc's 1.11 for 9.43 (8.5x), mild seed 1's 0.92 for 1.79
    # with no iron bound: bounded on the sample, the fit on every row was judged without it
    monkeypatch.setattr(represent, "REPRESENTATIVE_ABOVE", 10_000)
    monkeypatch.setattr(represent, "REPRESENTATIVE_SAMPLES", 5_000)
    sim, F, dip, rec = _long_arc(kind, seed, n_arc)
    accepted = 0
    for model in ("sphere", "axis"):
        try:
            run_ = run_calibration(rec, model=model, max_heading_error_deg=5.0)   # no accelerometer: at 75 deg dip
        except FitRefused as exc:
            assert "iron" in str(exc) or "coverage" in str(exc) or "too poorly" in str(exc), str(exc)
            continue
        accepted += 1
        cal = run_.calibration
        assert any(w.startswith("long recording") for w in cal.warnings)   # the sample path was taken
        pred = cal.quality.prediction
        if kind == "mild" and seed == 1 and model == "sphere":   # the full fit on the sample bounds the every-row fit
            assert pred.extra.get("iron_reference_model") == "full"
        if pred.extra.get("iron_reference_model") is not None:
            assert pred.level >= pred.extra["level_from_unresolved_iron"]
        assert worst_level_error_deg(cal, sim, F, dip) <= 5.0 * pred.level
    assert accepted or kind != "mild" or seed != 1, "mild seed 1's sphere is accepted, bounded: nothing judged"
