"""One rule for "good": every verdict names the limit, the part it judged, and why a larger total still passes."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from compasscal.data.quality_record import MISFIT_LABELS
from compasscal.live.refit import accepted_verdict
from compasscal.quality.verdict import heading_verdict, short_reasons

# a fit whose parameters are well determined (0.4 deg) but whose model misfit is not small (1.9 deg); the mounting
# rotation a magnetometer-only fit cannot see is assumed, stated apart, and neither predicted nor judged
MAG_ONLY = {"predicted_heading_error_deg": {"level": 2.0, "tilt30": 2.5, "level_from_parameters": 0.4,
                                            "tilt30_from_parameters": 0.35, "from_model_misfit": 1.9,
                                            "assumed": {"term": "the magnetometer-to-body rotation", "level": 2.2,
                                                        "how_to_measure": "calibrate with a gyro or accelerometer"}},
            "field_coverage_pct": 23.0}
FULL = {"predicted_heading_error_deg": {"level": 0.3, "tilt30": 0.4, "level_from_parameters": 0.3,
                                        "tilt30_from_parameters": 0.4}, "field_coverage_pct": 96.0}


def test_verdict_judges_the_whole_figure_and_states_the_assumed_term_apart():
    text = heading_verdict(MAG_ONLY, 1.0).sentence()
    assert "2 deg level" in text
    assert "judged against --max-heading-error 1 deg on the whole predicted figure 2.5 deg: above it" in text
    assert "the model's misfit" in text and "interference" in text       # the part that makes it up, and its fix
    assert "not predicted, not judged: the magnetometer-to-body rotation could add 2.2 deg" in text
    assert "on the whole predicted figure 0.4 deg: within it" in heading_verdict(FULL, 1.0).sentence()
    assert not heading_verdict(MAG_ONLY, 1.0).within_limit and heading_verdict(FULL, 1.0).within_limit


def test_live_says_good_only_within_the_limit_with_every_orientation():
    missing = SimpleNamespace(missing_attitudes=["nose down", "left side"], missing_field_regions=[])
    seen = SimpleNamespace(missing_attitudes=[], missing_field_regions=[])
    assert accepted_verdict(FULL, 1.0, seen).startswith("good: save (")
    text = accepted_verdict(MAG_ONLY, 1.0, missing)
    assert text.startswith("accepted: save, or keep turning") and "nose down, left side missing" in text
    assert "23 % of cells" in text and "--max-heading-error 1 deg" in text
    assert accepted_verdict(FULL, 1.0, missing).startswith("accepted:")   # orientations missing: not "good"


def test_long_reasons_become_a_short_list():
    reason = "; ".join(f"clause {k} " + "x" * 300 for k in range(7))
    items = short_reasons(reason)
    assert len(items) == 5 and all(len(i) <= 200 for i in items) and items[-1] == "and 3 more (see the warnings)"


def _rotated(fields, deg):
    import numpy as np
    t = np.radians(deg)
    rz = np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])
    return fields @ rz.T


def test_compass_consistency_applies_each_firmwares_prearm_limits(rng):
    import numpy as np
    from compasscal.quality.verdict import compass_consistency, consistency_from_angle
    # a level vehicle turning through every heading: 200 mGauss horizontal, 450 mGauss down
    yaw = np.linspace(0, 2 * np.pi, 400)
    a = np.column_stack([200 * np.cos(yaw), 200 * np.sin(yaw), np.full(yaw.size, 450.0)])
    assert compass_consistency(a, _rotated(a, 1.0)).sentence().startswith("compasses consistent")
    six = compass_consistency(a, _rotated(a, 6.0))
    assert six.disagree and not six.inconsistent and six.xy_angle_deg == pytest.approx(6.0, abs=1e-6)
    # 70 deg apart horizontally (> ArduPilot's 60), 27 deg in 3-D under a 450 mGauss vertical (< PX4's 60)
    seventy = compass_consistency(a, _rotated(a, 70.0))
    assert seventy.inconsistent and seventy.failing_fraction == {"ArduPilot": 1.0, "PX4": 0.0}
    assert "compasses inconsistent" in seventy.sentence() and "60 deg (horizontal)" in seventy.sentence()
    # the same directions, one compass 60 % stronger horizontally: ArduPilot's 200 mGauss length check fails
    long = a * np.array([1.6, 1.6, 1.0])
    length = compass_consistency(a, long)
    assert length.failing_fraction["ArduPilot"] == 0.0 and length.xy_length_diff_mgauss == pytest.approx(120.0)
    longer = compass_consistency(a, a * np.array([2.1, 2.1, 1.0]))
    assert longer.failing_fraction["ArduPilot"] == 1.0 and longer.failing_fraction["PX4"] == 0.0
    assert consistency_from_angle(65.0).inconsistent and not consistency_from_angle(6.1).inconsistent
    assert consistency_from_angle(6.1).disagree


def test_refusal_page_headline_is_short(tmp_path):
    from compasscal.report import write_refusal_report
    from compasscal.simulation import simulate

    rec = simulate(300, motion="sphere", seed=3).recording
    reason = ("coverage too poor: 5 orientations missing (nose down, left side, right side, upside down, tail down); "
              + "; ".join(f"model {k}: undetermined because the field directions span too little " + "x" * 120
                          for k in range(5)))
    html = write_refusal_report(rec, reason, tmp_path / "r").read_text()
    import re
    headline = re.search(r'data-key="verdict_headline">([^<]*)<', html).group(1)
    assert headline.startswith("coverage too poor") and len(headline) <= 200
    assert html.count("model 1: undetermined") == 1


@pytest.mark.parametrize("model_misfit, structure", [(1.8, 1.3), (1.2, 1.4)])
def test_verdict_names_only_the_misfit_measure_that_enters(model_misfit, structure):
    """Only the largest misfit measure enters the figure (prediction.measured_misfit_deg); the verdict's "largest
    parts" must not name the other as a part (the page lists it under alternatives, not added: review of partsadd)."""
    pred = {"level": 1.9, "tilt30": 2.0, "from_model_misfit": model_misfit, "from_residual_structure": structure}
    text = heading_verdict({"predicted_heading_error_deg": pred}, 2.5).sentence()
    counted, other = (("model's misfit", "residual's structure") if model_misfit > structure
                      else ("residual's structure", "model's misfit"))
    assert counted in text and other not in text


def test_verdict_counts_the_iron_a_simpler_model_leaves_out_as_the_pipeline_does():
    """The iron a simpler model leaves out (``{key}_from_unresolved_iron``, a file key outside the record's fields)
    is a misfit measure like the others: where it is the largest, it is the one that enters, so the verdict must
    not name the smaller model misfit as a part. The verdict and the pipeline take it by one rule
    (``quality_record.largest_misfit_measure``); before, the verdict read the record's attributes, missed the iron
    and named the model misfit (1.4 deg, above half the 2.5 deg limit) as a part of the figure; then it named no
    part in the iron's place, while the refusal and the pages name "unresolved iron" (review of misc)."""
    from compasscal.data.quality_record import largest_misfit_measure
    from compasscal.pipeline.prediction import measured_misfit_deg

    pred = {"level": 1.9, "tilt30": 2.0, "from_model_misfit": 1.4, "level_from_unresolved_iron": 1.6}
    assert largest_misfit_measure(pred) == "level_from_unresolved_iron"
    assert measured_misfit_deg(pred, "level") == 1.6
    verdict = heading_verdict({"predicted_heading_error_deg": pred}, 2.5)
    text = verdict.sentence()
    assert "model's misfit" not in text
    # the iron is named in its place, with its value and its fix, in the words the pages and the refusal use
    assert len(verdict.beyond_limit) == 1
    assert verdict.beyond_limit[0].startswith(f"the {MISFIT_LABELS['level_from_unresolved_iron']} (")
    assert "(1.6 deg)" in verdict.beyond_limit[0] and "more orientations" in verdict.beyond_limit[0]
    assert "its largest parts: the unresolved iron" in text


def test_verdict_names_the_iron_at_30_deg_tilt_from_a_read_file():
    """The iron as a file gives it (a calibration's ``quality`` dict read into the record: the per-attitude iron in
    ``extra``, no attribute), the larger at 30 deg tilt: named with that value, not read as an attribute."""
    from compasscal.data.quality_record import CalibrationQuality

    pred = {"level": 1.9, "tilt30": 2.4, "from_model_misfit": 0.5, "level_from_unresolved_iron": 1.2,
            "tilt30_from_unresolved_iron": 1.7}
    record = CalibrationQuality.from_dict({"predicted_heading_error_deg": pred})
    beyond = heading_verdict(record, 2.5).beyond_limit
    assert len(beyond) == 1 and beyond[0].startswith("the unresolved iron (") and "(1.7 deg)" in beyond[0]


def test_verdict_names_the_inputs_own_misfit_where_it_enters():
    """An identity calibration's own misfit (``from_input_misfit``), the largest measure, is the one named."""
    pred = {"level": 1.9, "tilt30": 2.0, "from_input_misfit": 1.8, "from_residual_structure": 0.4}
    beyond = heading_verdict({"predicted_heading_error_deg": pred}, 2.5).beyond_limit
    assert len(beyond) == 1 and beyond[0].startswith(MISFIT_LABELS["from_input_misfit"]) and "(1.8 deg)" in beyond[0]
