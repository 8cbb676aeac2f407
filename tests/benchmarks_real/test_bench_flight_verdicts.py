"""bench_flight's verdicts: issue 20's (compasscal's whole-flight model against MAGFit's best valid fit) and the
additional one of the two per-fold columns (both methods choosing on each fold's training blocks alone)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from bench_flight import MAGFIT_PER_FOLD, PER_FOLD, PER_FOLD_VERDICT, flight_verdict  # noqa: E402


def scores(**extra):
    m = {"best": "offsets", "offsets": (50.0, 48.0), "compasscal": (49.0, 47.0), PER_FOLD: (52.0, 50.0),
         MAGFIT_PER_FOLD: (51.5, 49.0), "as logged": (60.0, 58.0)}
    m.update(extra)
    return m


def test_per_fold_verdict_compares_the_two_per_fold_columns_not_magfits_best():
    assert flight_verdict(scores()) == ("<= MAGFit + 1 mG", True)
    assert flight_verdict(scores(), **PER_FOLD_VERDICT) == ("<= MAGFit per fold + 1 mG", True)
    text, ok = flight_verdict(scores(**{MAGFIT_PER_FOLD: (50.5, 49.0)}), **PER_FOLD_VERDICT)
    assert not ok and "1.5 mG above MAGFit per fold" in text
    # issue 20's verdict is untouched by the per-fold columns: 52 per fold would miss MAGFit's best 50 by 2 mG
    assert flight_verdict(scores(**{MAGFIT_PER_FOLD: (40.0, 39.0)})) == ("<= MAGFit + 1 mG", True)


def test_per_fold_verdict_without_a_column():
    m = scores()
    del m[MAGFIT_PER_FOLD]          # no valid MAGFit fit on some fold's training blocks
    assert flight_verdict(m, **PER_FOLD_VERDICT) == ("no valid MAGFit fit", None)
    m = scores(**{MAGFIT_PER_FOLD: (65.0, 60.0)})
    del m[PER_FOLD]                 # compasscal refused a fold: right only if MAGFit's per-fold pick is no better
    assert flight_verdict(m, **PER_FOLD_VERDICT) == ("refused; MAGFit per fold no better than onboard", True)
    assert not flight_verdict(m, "predicted error 11 deg")[1]    # MAGFit's best (50) beats onboard (60)
