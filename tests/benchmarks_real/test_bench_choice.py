"""bench_choice's pair counting against known answers: a criterion agrees where it orders a pair as the realised
heading does, ties and undefined values are not counted, resolved counts leave out pairs within the tie tolerance,
and the dip rule is the choice's own (the simplest unless the best is lower by more than DIP_MIN_GAIN)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parents[2] / "benchmarks"
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE / "real"))

pytest.importorskip("tomllib", reason="the real-data benchmark needs Python 3.11 (tomllib)")
import bench_choice as BC  # noqa: E402
from compasscal.pipeline import choice  # noqa: E402

NAN = float("nan")


def cand(realised, lag, kin, dip, scatter, bic, n_eff=None):
    # n_eff: the held-back still samples' effective count the dip rule needs (default: just enough)
    return {"realised": realised, "realised_lag": lag, "kinematic": kin, "dip": dip, "field scatter": scatter,
            "BIC": bic, "dip_n_eff": choice.DIP_MIN_SAMPLES if n_eff is None else n_eff}


def test_agreement_orders_a_pair_as_the_realised_heading_does():
    a, b = cand(3.0, 2.0, 1.0, 2.0, 0.5, NAN), cand(4.0, 1.5, 2.0, 1.0, 0.5, -10.0)
    assert BC.agreement(a, b, "kinematic", "realised") is True      # lower criterion, lower heading
    assert BC.agreement(a, b, "dip", "realised") is False
    assert BC.agreement(a, b, "kinematic", "realised_lag") is False   # lag removed, b has the lower heading
    assert BC.agreement(a, b, "field scatter", "realised") is None    # a tie of the criterion decides nothing
    assert BC.agreement(a, b, "BIC", "realised") is None              # the input as logged has no BIC


def test_fraction_counts_defined_pairs_and_resolved_ones_apart():
    res = {"cands": {"as logged": cand(3.0, 2.0, 1.0, 2.0, 0.5, NAN), "sphere": cand(3.05, 2.5, 2.0, 1.0, 0.6, 1.0),
                     "full": cand(5.0, 4.0, 3.0, 3.0, 0.7, 0.0)}}
    rows = BC.pair_rows("r", res)
    assert [r["pair"] for r in rows] == ["as logged vs sphere", "as logged vs full", "sphere vs full"]
    # kinematic orders all three as realised; dip gets "as logged vs sphere" wrong (0.05 deg apart: a tie)
    assert BC.fraction(rows, "kinematic", "realised", False) == "3 of 3 (100 %)"
    assert BC.fraction(rows, "dip", "realised", False) == "2 of 3 (67 %)"
    assert BC.fraction(rows, "dip", "realised", True) == "2 of 2 (100 %)"
    # BIC: the one model pair, ordered the wrong way round (full's lower BIC, its worse heading)
    assert BC.fraction(rows, "BIC", "realised", False) == "0 of 1 (0 %)"


def test_the_dip_rule_is_the_choices_own():
    gain = choice.DIP_MIN_GAIN
    models = {"sphere": cand(0, 0, 0, 1.0, 0, 0), "full": cand(0, 0, 0, 1.0 - gain / 2, 0, 0)}
    assert BC.dip_rule(models) == "sphere"      # less than DIP_MIN_GAIN lower: the simplest
    models["full"]["dip"] = 1.0 - 2 * gain
    assert BC.dip_rule(models) == "full"
    models["full"]["dip_n_eff"] = choice.DIP_MIN_SAMPLES - 1
    assert BC.dip_rule(models) == ""            # the best scored on too few effective samples: no rule
    models["full"]["dip_n_eff"] = choice.DIP_MIN_SAMPLES
    models["full"]["dip"] = math.nan
    assert BC.dip_rule(models) == ""            # not evaluated for every model: no rule
    models["full"]["dip"] = 0.0
    assert BC.dip_rule(models) == ""            # a cost of 0 is no measure either (choice.dip_pick's own guard)
    assert choice.dip_pick({"sphere": 1.0, "full": 0.0}, lambda n: choice.DIP_MIN_SAMPLES) == (None, None)
