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


def test_as_logged_applies_the_scale_the_firmware_applies():
    """ArduPilot multiplies by COMPASS_SCALE only inside COMPASS_MIN/MAX_SCALE_FACTOR (0.85-1.4, the DataFlash
    reader's SCALE_RANGE): 1.35 is applied, 0.82 is not; where the reader recorded its own finding, that decides."""
    import numpy as np
    import bench_flight as BF
    from types import SimpleNamespace
    samples = SimpleNamespace(residual_mode=False, raw=np.array([[100.0, -50.0, 200.0]]))
    base = {"autopilot": "ardupilot", "diagonals": [1.0, 1.0, 1.0], "offdiagonals": [0.0, 0.0, 0.0],
            "offsets": [10.0, 0.0, -20.0]}
    shifted = samples.raw + np.array([10.0, 0.0, -20.0])
    np.testing.assert_allclose(BF.onboard_field(samples, dict(base, scale=1.35)), 1.35 * shifted)
    np.testing.assert_allclose(BF.onboard_field(samples, dict(base, scale=0.82)), shifted)
    np.testing.assert_allclose(BF.onboard_field(samples, dict(base, scale=1.1, scale_applied=False)), shifted)


def test_exportable_choice_applies_compasscals_rule_to_the_models_the_export_writes(monkeypatch):
    """Where the default export refuses the chosen model, the headline scores the model compasscal's own rule picks
    among those it writes: the simplest within SIMPLER_WITHIN of the best exportable held-back residual."""
    import bench_flight as BF
    from compasscal.flight.fit import ModelScore
    sc = [ModelScore("offsets", False, 1, 1, True, heldout_plain=33.0),
          ModelScore("iron", False, 1, 1, True, heldout_plain=30.1),
          ModelScore("iron", True, 1, 1, True, heldout_plain=29.9),     # within 1 % of 29.9: iron (simpler) wins
          ModelScore("rotation", True, 1, 1, True, heldout_plain=20.4),  # the best, but the export refuses it
          ModelScore("scale", True, 1, 1, False, heldout_plain=10.0)]    # not determined: never a candidate
    whole = type("W", (), {"scores": sc})()
    monkeypatch.setattr(BF, "fit_any", lambda samples, structure, with_signal, **kw: (structure, with_signal))
    monkeypatch.setattr(BF, "export_refusal", lambda fit, *a: "refused" if fit[0] == "rotation" else None)
    assert BF.exportable_choice(None, 0.0, whole, None, 0) == ("iron", False)
    monkeypatch.setattr(BF, "export_refusal", lambda fit, *a: "refused")    # the log's refusal: none writes
    assert BF.exportable_choice(None, 0.0, whole, None, 0) is None


def test_magfit_validity_is_its_whole_fit_rule_not_every_folds(monkeypatch):
    """magfit.js checks the ranges on the fit of the whole log only: a fit invalid on some fold's training blocks
    but valid on all the samples stays valid (it was marked invalid if any fold was), and one invalid on all of them
    is invalid whatever its folds say -- by the firmware's limits (``valid``, the benchmark's rule) and by MAGFit's
    own ranges (``own_valid``, shown beside it) alike."""
    import dataclasses
    import bench_flight as BF
    from compasscal.flight import simulated_log
    from compasscal.simulation.flight import simulate_flight
    samples = BF.prepare_samples(simulated_log(simulate_flight(seed=3, duration_s=120.0)[0]), 0)
    n = samples.raw.shape[0]
    real = BF.magfit_fits

    def folds_invalid(raw, *a):          # "offsets": invalid on every fold, valid on the whole; "scale" the reverse
        whole = raw.shape[0] == n
        out = []
        for mf in real(raw, *a):
            v = whole if mf.name == "offsets" else (not whole if mf.name == "scale" else mf.valid)
            out.append(dataclasses.replace(mf, valid=v, fw_valid=v))
        return out
    monkeypatch.setattr(BF, "magfit_fits", folds_invalid)
    res = BF.heldout(samples, 0.0, {}, None)
    for rule in ("valid", "own_valid"):
        assert res[rule]["offsets"] is True and res[rule]["scale"] is False


def test_per_fold_comparison_holds_both_methods_to_the_firmwares_rule():
    """compasscal's per-fold choice goes through ``exported`` (the export, or on a residual-mode compass the
    firmware's limits on the fit's values) as MAGFit's per-fold pick is held to the limits on each fold: a refused
    fold fit refuses the column (judged by the refusal rule), an accepted one is scored."""
    import bench_flight as BF
    from types import SimpleNamespace
    import numpy as np
    from compasscal.export.form import PX4_LIMITS
    from compasscal.flight import simulated_log
    from compasscal.simulation.flight import simulate_flight
    samples = BF.prepare_samples(simulated_log(simulate_flight(seed=3, duration_s=120.0)[0]), 0)
    res = BF.heldout(samples, 0.0, {}, None, exported=lambda fit, s: "offsets too high")
    assert PER_FOLD not in res["r"] and res["r"][PER_FOLD + "_refused"].endswith("fold's fit: offsets too high")
    res = BF.heldout(samples, 0.0, {}, None, exported=lambda fit, s: None)
    assert np.isfinite(res["r"][PER_FOLD]).all()
    # the values rule: PX4's raw radius 0.2-0.7 gauss; W = I at the simulated field passes, W = 0.0139 I does not
    field = SimpleNamespace(expected_body=lambda lag: np.full((4, 3), 48.0 / np.sqrt(3)))   # |b| 48 uT
    fit = SimpleNamespace(W=np.eye(3), offset=np.array([5.0, -3.0, 2.0]), units="uT")
    assert BF.parameter_refusal(fit, field, 0.0, PX4_LIMITS) is None
    fit.W = np.eye(3) * 0.0139
    assert "radius 34.5 gauss" in BF.parameter_refusal(fit, field, 0.0, PX4_LIMITS)


def test_residual_mode_is_fit_only_only_where_the_export_composes_no_model():
    """A PX4 residual-mode compass the export composes with the log's CAL_MAGn_* is judged as the firmware applies
    it; only one whose every model it refuses is "fit only". MAGFit's fits whose parameters the log's firmware lacks
    (no CAL_MAGn_*ODIAG: soft iron; no CAL_MAGn_*COMP: motor term) are not valid, as compasscal's are refused."""
    import bench_flight as BF
    from flight_tables import fit_only
    assert fit_only({"residual_mode": True, "fit_only": True})
    assert not fit_only({"residual_mode": True, "fit_only": False})
    params = {"CAL_MAG0_XOFF": 0.0, "CAL_MAG0_XSCALE": 1.0}          # PX4 1.9: no ODIAG, no COMP
    onboard = {"autopilot": "px4", "index": 0, "parameters": params}
    motor = {"offsets + MOT", "scale + MOT", "iron + MOT"}
    # soft iron is judged per fit by what dropping its off-diagonals costs (heldout's odiag_loss), not by name
    assert BF.px4_untakeable(onboard) == motor
    params.update({f"CAL_MAG0_{a}COMP": 0.0 for a in "XYZ"})          # where COMP is added: not told
    assert BF.px4_untakeable(onboard) == motor
    params["CAL_MAG0_PRIO"] = 50                                       # the sensors module's: the raw reading
    assert BF.px4_untakeable(onboard) == frozenset()
    del params["CAL_MAG0_PRIO"]
    params.update({f"CAL_MAG0_{a}ODIAG": 0.0 for a in "XYZ"})
    assert BF.px4_untakeable(onboard) == frozenset()


def test_untakeable_fits_are_no_candidates_of_either_method():
    import bench_flight as BF
    from compasscal.flight import simulated_log
    from compasscal.simulation.flight import simulate_flight
    samples = BF.prepare_samples(simulated_log(simulate_flight(seed=3, duration_s=120.0)[0]), 0)
    untakeable = frozenset({"iron + MOT", "offsets + MOT", "scale + MOT"})
    res = BF.heldout(samples, 0.0, {}, None, untakeable=untakeable)
    assert not any(res["valid"][name] for name in untakeable)
    assert not any("+ MOT" in m for m in res["mf_models"]) and not any("+ I" in m for m in res["models"])


def test_off_diagonals_a_firmware_cannot_take_hold_both_methods_to_the_exports_rule():
    """A PX4 residual whose firmware has no CAL_MAGn_*ODIAG (``odiag_loss``: the firmware applies E times a fit's
    field, at a heading cost): every method's fits are scored as applied, MAGFit's not valid where the cost is above
    the export's limit (as the export refuses compasscal's), and where the export refuses compasscal's per-fold
    choice the model it writes by compasscal's rule (``exportable``) is scored instead, as in the headline."""
    import bench_flight as BF
    import numpy as np
    from compasscal.flight import simulated_log
    from compasscal.simulation.flight import simulate_flight
    samples = BF.prepare_samples(simulated_log(simulate_flight(seed=3, duration_s=120.0)[0]), 0)
    # what the firmware applies to a fit with off-diagonals; not symmetric, so that a transposed E shows
    e = np.array([[1.05, 0.03, 0.0], [-0.02, 0.95, 0.01], [0.0, 0.004, 1.0]])

    def loss(w):                                       # off-diagonals cost 100 deg per unit: soft iron refused
        off = float(np.abs(w - np.diag(np.diag(w))).max())
        return None if off == 0.0 else (e, 100.0 * off)
    plain = BF.heldout(samples, 0.0, {}, None)
    res = BF.heldout(samples, 0.0, {}, None, odiag_loss=loss, exported=lambda f, s: "iron" if f.structure in (
        "iron", "rotation") else None, exportable=lambda s, f: ("offsets", False))
    assert plain["valid"]["iron"] and not res["valid"]["iron"] and res["valid"]["offsets"] == plain["valid"]["offsets"]
    assert np.allclose(res["r"]["compasscal offsets"], plain["r"]["compasscal offsets"])   # diagonal: as fitted
    assert not np.allclose(res["r"]["compasscal iron"], plain["r"]["compasscal iron"])     # scored as applied
    assert not np.allclose(res["r"]["iron"], plain["r"]["iron"])
    assert np.isfinite(res["r"][PER_FOLD]).all() and not any(m.startswith(("iron", "rotation")) for m in res["models"])
    # applied means E times each corrected field, for compasscal's fits (``applied``) and MAGFit's alike
    out = np.random.default_rng(1).normal(size=(6, 3))
    assert np.allclose(BF.applied(out, np.ones((3, 3)), loss), np.einsum("ij,nj->ni", e, out))
    b = samples.expected_body(0.0)
    as_fitted = {mf.name: mf for mf in BF.magfit_fits(samples.raw, b, samples.signal, samples.units)}
    (mf,) = [m for m in BF.magfit_fits(samples.raw, b, samples.signal, samples.units, odiag_loss=loss)
             if m.name == "iron"]
    x = as_fitted["iron"].apply(samples.raw, samples.signal)
    assert np.allclose(mf.apply(samples.raw, samples.signal), np.einsum("ij,nj->ni", e, x))
