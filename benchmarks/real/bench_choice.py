"""Does each model-choice criterion rank the models as their realised heading does? (issue 20, item 5)

Run:  .venv/bin/python benchmarks/real/bench_choice.py [--quick]      (prints Markdown; progress on stderr)

On every recording with heading truth (the BROAD trials' optical attitude, ``*.ref.csv``; bench_real's cases and
its 60/40 split: fit on the first 60 %, score on the last 40 %), auto is run on the fitting part and its choice is
captured where it is made (``pipeline.choice.by_heading``): the recording it chooses on (lag-compensated where auto
compensates), the training fits of every usable model (7 of the 10 blocks of ``identity.held_back_rows``) and their
BIC. Each candidate -- every usable model and the input as logged -- is taken as auto would hand it out
(``choice.handed_out``: a sensor-frame fit with its gyro-measured rotation where that is significant) and
* its **realised** heading error is scored on the held-back 40 % (bench_real's ``scoring.score``: heading RMS per
  sample against the optical yaw, offset removed), as the firmware applies it (no lag) and with the recording's
  measured lag removed (``scoring.measured_lag_s``), and
* each criterion is read on the fitting part's own held-back blocks, as auto reads it: **kinematic**
  (``choice.held_back_cost``, field directions 1 s apart against the gyro), **dip** (``choice.dip_cost``, the dip
  angle's std over the held-back quasi-static samples), **field scatter** (``choice.scatter_cost``, std|b|/mean|b|
  over the held-back rows) and **BIC** (the field-strength BIC of the model fitted on every fitting row; models
  only: the input as logged has none).
For every pair of candidates a criterion *agrees* where it orders the two as their realised heading does. Pairs whose
realised headings differ by at most bench_real's tolerance (0.1 deg) are printed but counted apart ("resolved" counts
only the others): their order is within what another split could turn. Two runs per recording: with the gyro (the
choice auto makes on BROAD) and with the gyro column removed (the choice auto makes without one: the dip criterion's
case; the sensor-frame fits then get no rotation). Tuning and judging sets (``manifest.toml``) are printed apart; the
dip criterion's threshold (``choice.DIP_MIN_GAIN``) is set on the tuning set only. Each criterion is also counted
on the pairs every criterion of the table is defined on (the same pairs for all), and each rule's summed heading is
also given as handed out: where the identity check handed out the input as logged, that is taken as what every rule
hands out (the check compares the chosen fit with the input; on BROAD the input wins by a wide margin there).
"""

from __future__ import annotations

import argparse
import functools
import itertools
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from compasscal import run_calibration  # noqa: E402
from compasscal.core.errors import CompassCalError  # noqa: E402
from compasscal.pipeline import choice as C  # noqa: E402

import bench_real as B  # noqa: E402
import scoring as S  # noqa: E402
from peers.ellipsoid import fit_ellipsoid_algebraic  # noqa: E402

AS_LOGGED = "as logged"
CRITERIA = ("kinematic", "dip", "field scatter", "BIC")
#: realised headings this close are a tie (bench_real's target (b) tolerance)
TIE_DEG = B.TOLERANCE_DEG
VARIANTS = ("with the gyro", "gyro removed")


class _Applied:
    """A calibration as ``scoring.score`` reads it: ``apply(mag)``."""

    def __init__(self, calibrate):
        self.apply = calibrate


def captured(rec):
    """(the recording auto chose on, the models it chose among, their BIC, its Choice with a training fit of every
    one of them) from ``run_calibration(rec)``, and auto's model (or its refusal); None where auto refused before
    choosing. The last choice made counts (after a late refusal auto chooses again among the rest)."""
    got = []
    original = C.by_heading

    def spy(r, names, bic, refit, default):
        made = original(r, names, bic, refit, default)
        train = made.train if made.train is not None else C.training_rows(len(r))[0]
        fits = {n: made.fits[n] if n in made.fits else refit(n, train) for n in names}
        got.append((r, list(names), dict(bic), made, fits, default))
        return made

    C.by_heading = spy
    try:
        try:
            answer = str(run_calibration(rec).calibration.model)
        except CompassCalError as exc:
            answer = "refused: " + str(exc).split(":")[0]
    finally:
        C.by_heading = original
    return (got[-1] if got else None), answer


def candidates(case, rec, lag_s: Callable[[], float]) -> dict | None:
    """Each candidate's realised heading (headline and with the recording's measured lag, ``lag_s()`` (s), removed)
    and criteria; None where auto chose nothing."""
    got, answer = captured(rec)
    if got is None:
        return None
    r, names, bic, made, fits, default = got
    lag = lag_s()
    out = {}
    for name in [AS_LOGGED] + names:
        fit = None if name == AS_LOGGED else fits[name]
        applied = _Applied(C.handed_out(made, r, fit))
        head = S.score(case, applied)["rms"]
        no_lag = S.score(case, applied, lag)["rms"] if np.isfinite(lag) else float("nan")
        crit = {"kinematic": C.held_back_cost(made, r, fit), "dip": C.dip_cost(made, r, fit),
                "field scatter": C.scatter_cost(made, r, fit),
                "BIC": float("nan") if fit is None else float(bic[name])}
        out[name] = {"realised": head, "realised_lag": no_lag, **crit, "dip_n_eff": C.dip_n_eff(made, r, fit)}
    return {"cands": out, "answer": answer, "chosen": made.chosen, "criterion": made.figures.get("criterion", ""),
            "default": default}


def dip_rule(models: dict) -> str:
    """The model the dip criterion's rule (``choice.dip_pick``, auto's without a gyro) takes among ``models`` (on the
    variant with the gyro what it would choose there: auto uses the kinematic criterion); "" where it cannot decide."""
    pick, _ = C.dip_pick({n: v["dip"] for n, v in models.items()}, lambda n: models[n]["dip_n_eff"])
    return pick or ""


def choice_rows(part: dict) -> list[str]:
    """Per recording: the realised heading (as applied; lag removed) of the model auto chose, of the one the dip
    criterion's rule takes, of the one the choice before issue 20 makes (full-accel where its rotation holds up,
    else BIC), and of the best model."""
    L = ["| recording | auto's choice | realised | dip rule | realised | before (full-accel, then BIC) | realised "
         "| best model | realised |", "|---|---|---|---|---|---|---|---|---|"]
    tot, out = np.zeros((4, 2)), np.zeros((4, 2))
    decided = []
    for name, r in part.items():
        res = r["res"]
        models = {n: v for n, v in res["cands"].items() if n != AS_LOGGED}
        best = min(models, key=lambda n: models[n]["realised"])
        by_dip = dip_rule(models)
        decided += [by_dip] if by_dip else []
        picks = (res["chosen"], by_dip or res["default"], res["default"], best)
        # handed out: where the identity check handed out the input, it is taken as handed out by every rule
        shown = res["cands"][AS_LOGGED] if res["answer"] == "identity" else None
        for i, n in enumerate(picks):
            tot[i] += (models[n]["realised"], models[n]["realised_lag"])
            got = shown or models[n]
            out[i] += (got["realised"], got["realised_lag"])
        L.append(f"| {name} | " + " | ".join(f"{n} | {fmt(models[n]['realised'])} ({fmt(models[n]['realised_lag'])})"
                                              for n in picks) + " |")
    L.append("| **sum** | | " + " | | ".join(f"{a:.2f} ({b:.2f})" for a, b in tot) + " |")
    L.append("| **sum handed out** (the input where the identity check hands it out) | | "
             + " | | ".join(f"{a:.2f} ({b:.2f})" for a, b in out) + " |")
    L += ["", f"The dip rule decides on {len(decided)} of {len(part)} trials ("
          + ", ".join(f"{n} {decided.count(n)}" for n in sorted(set(decided))) + ")." if decided else
          f"The dip rule decides on none of {len(part)} trials."]
    return L


def agreement(a: dict, b: dict, crit: str, key: str) -> bool | None:
    """Whether ``crit`` orders a and b as their realised ``key`` does (None: not defined for this pair)."""
    d_real, d_crit = a[key] - b[key], a[crit] - b[crit]
    if not (math.isfinite(d_real) and math.isfinite(d_crit)) or d_real == 0 or d_crit == 0:
        return None
    return (d_real > 0) == (d_crit > 0)


def fmt(x: float, p: int = 2) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{p}f}"


def yes_no(v: bool | None) -> str:
    return "-" if v is None else ("yes" if v else "**no**")


def pair_rows(name: str, res: dict) -> list[dict]:
    rows = []
    for (na, a), (nb, b) in itertools.combinations(res["cands"].items(), 2):
        rows.append({"recording": name, "pair": f"{na} vs {nb}", "d": a["realised"] - b["realised"],
                     "d_lag": a["realised_lag"] - b["realised_lag"],
                     **{f"{c}|{k}": agreement(a, b, c, k) for c in CRITERIA for k in ("realised", "realised_lag")}})
    return rows


def fraction(rows: list[dict], crit: str, key: str, resolved: bool) -> str:
    dk = "d" if key == "realised" else "d_lag"
    got = [r[f"{crit}|{key}"] for r in rows if r[f"{crit}|{key}"] is not None
           and (not resolved or abs(r[dk]) > TIE_DEG)]
    if not got:
        return "-"
    return f"{sum(got)} of {len(got)} ({100 * sum(got) / len(got):.0f} %)"


def shared_pairs(rows: list[dict]) -> list[dict]:
    """The pairs on which every criterion defined on any of ``rows`` is defined (each criterion counted on the same
    pairs: BIC has no input-as-logged pair, the kinematic one no pair without the gyro)."""
    named = [c for c in CRITERIA if any(r[f"{c}|realised"] is not None for r in rows)]
    return [r for r in rows if all(r[f"{c}|realised"] is not None for c in named)]


def render(results: dict, elapsed: float, quick: bool) -> str:
    L = ["# Model-choice criteria against realised heading (issue 20, item 5)\n",
         f"Generated by `python benchmarks/real/bench_choice.py{' --quick' if quick else ''}` in {elapsed:.0f} s; "
         "protocol in the script's docstring. Heading RMS (deg) on bench_real's held-back 40 %; criteria on the "
         "fitting part's own held-back blocks, as auto reads them (kinematic, dip: deg; field scatter: deg, 1 = 1 "
         "rad; BIC). A pair *agrees* where the criterion orders it as the realised heading does; *resolved*: "
         f"pairs whose realised headings differ by more than {TIE_DEG:g} deg.\n"]
    for variant in VARIANTS:
        for which in ("judging", "tuning"):
            part = {n: r for n, r in results[variant].items() if r["set"] == which and r["res"] is not None}
            if not part:
                continue
            L += [f"## {which.capitalize()} set, {variant}\n",
                  "| recording | candidate | realised | lag removed | kinematic | dip | field scatter | BIC | "
                  "auto's choice |", "|---|---|---:|---:|---:|---:|---:|---:|---|"]
            for name, r in part.items():
                res = r["res"]
                for cand, v in res["cands"].items():
                    mark = f"{res['chosen']} ({res['criterion']}); handed out: {res['answer']}" \
                        if cand == res["chosen"] else ""
                    L.append(f"| {name} | {cand} | {fmt(v['realised'])} | {fmt(v['realised_lag'])} | "
                             f"{fmt(v['kinematic'], 3)} | {fmt(v['dip'], 3)} | {fmt(v['field scatter'], 3)} | "
                             f"{fmt(v['BIC'], 0)} | {mark} |")
            rows = [p for n, r in part.items() for p in pair_rows(n, r["res"])]
            L += ["", "Each pair: does the criterion order it as the realised heading as applied does (its "
                  "lag-removed counts are in the summary below).\n",
                  "| recording | pair | realised a - b | lag removed a - b | " + " | ".join(CRITERIA) + " |",
                  "|---|---|---:|---:|" + "---|" * len(CRITERIA)]
            for p in rows:
                L.append(f"| {p['recording']} | {p['pair']} | {p['d']:+.2f} | {fmt(p['d_lag'])} | "
                         + " | ".join(yes_no(p[f'{c}|realised']) for c in CRITERIA) + " |")
            L += ["", f"**{which.capitalize()} set, {variant}: pairs each criterion orders as the realised heading "
                  "does**\n", "| criterion | as applied, all | as applied, resolved | lag removed, all | "
                  "lag removed, resolved |", "|---|---|---|---|---|"]
            for c in CRITERIA:
                L.append(f"| {c} | " + " | ".join(fraction(rows, c, k, res_) for k in ("realised", "realised_lag")
                                                   for res_ in (False, True)) + " |")
            shared = shared_pairs(rows)
            named = [c for c in CRITERIA if any(r[f"{c}|realised"] is not None for r in rows)]
            for c in named:
                L.append(f"| {c}, on the pairs all of {', '.join(named)} are defined on | "
                         + " | ".join(fraction(shared, c, k, res_) for k in ("realised", "realised_lag")
                                      for res_ in (False, True)) + " |")
            L += ["", "(BIC: model pairs only, the input as logged has none; kinematic: with the gyro only.)", "",
                  f"**{which.capitalize()} set, {variant}: the model each rule chooses** (realised as applied; in "
                  "brackets lag removed; before the identity check, which may hand out the input instead)\n"]
            L += choice_rows(part) + [""]
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help=f"only {', '.join(B.QUICK)}")
    args = ap.parse_args(argv)
    if not B.REAL.is_dir():
        print(f"the shared recordings are not at {B.REAL.resolve()} (../shared/data relative to the repository)",
              file=sys.stderr)
        return 2
    manifest = S.load_manifest()
    t0 = time.perf_counter()
    cases = [c for c in B.load_cases(args.quick) if c.kind == "optical"]
    results: dict = {v: {} for v in VARIANTS}
    for k, case in enumerate(cases, 1):
        t1 = time.perf_counter()
        # one lag per recording (``scoring.measured_lag_s``), the same with the gyro column removed: measured once,
        # where a variant first needs it (its ellipsoid may not fit where auto refuses both)
        lag_s = functools.cache(lambda case=case: S.measured_lag_s(
            case, {"plain ellipsoid": fit_ellipsoid_algebraic(case.fit.mag, case.fit.units)}))
        for variant in VARIANTS:
            rec = case.fit if variant == VARIANTS[0] else replace(case.fit, gyro_rad_s=None)
            results[variant][case.name] = {"set": S.set_of(case.name, manifest), "res": candidates(case, rec, lag_s)}
        B.log(f"[{k}/{len(cases)}] {case.name}: {time.perf_counter() - t1:.1f} s")
    print(render(results, time.perf_counter() - t0, args.quick))
    return 0


if __name__ == "__main__":
    sys.exit(main())
