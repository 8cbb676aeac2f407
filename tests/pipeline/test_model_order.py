"""The model order and auto's by-BIC choice (``pipeline.model_order``): what they return on inputs whose answer is
known, and that the run's first pass orders and chooses with them on a simulated full-sphere recording."""

import numpy as np
import pytest

from compasscal.core.errors import FitRefused
from compasscal.data.recording import Recording
from compasscal.pipeline import model_order, run
from compasscal.pipeline.judge import MIN_STATIC_SAMPLES, Verdict
from compasscal.simulation.sensor import simulate


def _recording(with_accel: bool) -> Recording:
    return simulate(300, seed=1, with_accel=with_accel).recording


def test_auto_order_is_the_richest_first_with_full_accel_only_where_gravity_enters():
    assert model_order.auto_order(True) == ["full-accel", "full", "axis", "sphere"]
    assert model_order.auto_order(False) == ["full", "axis", "sphere"]
    assert model_order.auto_order(False) is not model_order.auto_order(False)   # a fresh list: callers may edit it


def test_model_order_auto_and_by_name():
    rec = _recording(True)
    still = np.ones(len(rec), dtype=bool)
    assert model_order.model_order("auto", rec, still, True, "the recording") == (model_order.auto_order(True), True)
    assert model_order.model_order("auto", rec, still, False, "the recording") == (model_order.auto_order(False),
                                                                                   False)
    few = np.zeros(len(rec), dtype=bool)
    few[:MIN_STATIC_SAMPLES - 1] = True
    assert model_order.model_order("auto", rec, few, True, "the recording") == (model_order.auto_order(False), False)
    assert model_order.model_order("sphere", rec, still, True, "the recording") == (["sphere"], True)


@pytest.mark.parametrize("with_accel, use_accel, n_still, says", [
    (False, True, 300, "the recording has none: use --model full"),
    (True, False, 300, "which --no-accel switched off"),
    (True, True, MIN_STATIC_SAMPLES - 1, f"at least {MIN_STATIC_SAMPLES} quasi-static accelerometer samples, "
                                         f"the sample has {MIN_STATIC_SAMPLES - 1}"),
])
def test_full_accel_by_name_is_refused_naming_what_is_missing(with_accel, use_accel, n_still, says):
    rec = _recording(with_accel)
    static = np.arange(len(rec)) < n_still
    with pytest.raises(FitRefused, match=says):
        model_order.model_order("full-accel", rec, static, use_accel, "the sample")
    static = np.ones(len(rec), dtype=bool)
    if with_accel and use_accel:
        assert model_order.model_order("full-accel", rec, static, use_accel, "the sample") == (["full-accel"], True)


def test_reference_models_are_the_richer_models_auto_fits():
    for gravity, richer in ((True, ["full-accel", "full", "axis"]), (False, ["full", "axis"])):
        assert model_order.reference_models("sphere", gravity) == richer
        assert model_order.reference_models("axis", gravity) == richer[:-1]
        for name in ("full", "full-accel"):
            assert model_order.reference_models(name, gravity) == []
        assert model_order.reference_models("minmax", gravity) == ["full"]


def _verdicts(bic: dict[str, float]) -> dict[str, Verdict]:
    return {n: Verdict([], {"bic": b}) for n, b in bic.items()}


def test_by_bic_prefers_full_accel_then_the_lowest_bic_then_the_first():
    verdicts = _verdicts({"full-accel": 9.0, "full": 3.0, "axis": 1.0, "sphere": 2.0})
    assert model_order.by_bic(["full-accel", "full", "axis", "sphere"], verdicts) == "full-accel"
    assert model_order.by_bic(["full", "axis", "sphere"], verdicts) == "axis"
    assert model_order.by_bic(["full", "sphere"], verdicts) == "sphere"
    assert model_order.by_bic(["full"], verdicts) == "full"
    tie = _verdicts({"full": 1.0, "axis": 1.0})
    assert model_order.by_bic(["full", "axis"], tie) == "full"
    assert model_order.by_bic(["axis", "full"], tie) == "axis"
    assert model_order.bics(["full", "axis"], verdicts) == {"full": 3.0, "axis": 1.0}


@pytest.mark.parametrize("with_accel", [False, True])
def test_the_first_pass_orders_and_chooses_with_them(with_accel):
    rec = simulate(1000, seed=2, with_accel=with_accel).recording
    p = run._fit_pass(rec, "auto", None, True, 2.5, None)
    assert p.order == model_order.auto_order(with_accel)
    # a full sphere with 5 % soft iron: every model is supported; the full fit's BIC is lowest (the truth is a full
    # soft-iron matrix) and, with an accelerometer, full-accel comes first whatever its BIC
    assert p.usable == p.order
    assert p.chosen == model_order.by_bic(p.usable, p.verdicts) == ("full-accel" if with_accel else "full")
