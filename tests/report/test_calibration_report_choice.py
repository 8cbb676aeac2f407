"""The calibrate page's candidate table states the rule auto applied, as the calibration records it (the model
choice's criterion), never a rule re-derived from the BICs."""

from __future__ import annotations

import re
from dataclasses import replace

from compasscal.report import write_calibration_report
from compasscal.report.calibration_report import _candidates_html


def _verdicts(html: str) -> dict[str, str]:
    """model -> its verdict cell, from the candidate table."""
    rows = re.findall(r"<tr>(.*?)</tr>", html, flags=re.S)
    cells = [re.findall(r"<td[^>]*>(.*?)</td>", r, flags=re.S) for r in rows]
    return {c[0]: c[-1] for c in cells if c}


def _note(html: str) -> str:
    return re.search(r'data-key="model_choice_rule">(.*?)</p>', html, flags=re.S).group(1)


def test_full_accel_first_is_the_rule_stated(paper_run, tmp_path):
    """The paper's compass: full-accel's rotation holds up, so auto takes it although axis has the lowest BIC."""
    cal = paper_run.calibration
    choice = cal.quality.extra["model_choice"]
    assert cal.model == "full-accel" and choice["criterion"] == "full-accel first, then BIC"
    bic = {n: c["bic"] for n, c in cal.quality.candidates.items()}
    assert min(bic, key=bic.get) != "full-accel"      # the case the referee found: BIC alone would not pick it
    page = write_calibration_report(paper_run, tmp_path / "rep").read_text()
    section = page[page.index('id="candidates"'):]
    verdicts = _verdicts(section[:section.index("</table>")])
    assert verdicts["full-accel"] == "chosen (full-accel, its rotation held up)"
    assert {verdicts[n] for n in bic if n != "full-accel" and not cal.quality.candidates[n]["refused"]} \
        == {"not chosen (full-accel comes first where it holds up)"}
    note = _note(section)
    assert "full-accel wherever it is not refused" in note and "lowest BIC among those not refused" in note
    # the gate that kept the held-back criterion out is named as the calibration recorded it
    if choice.get("why"):
        assert "held-back heading criterion was not used: cannot decide here" in note
    assert "auto chooses the model with the lowest BIC" not in page


def _with_choice(cal, chosen: str, figures: dict | None, requested: str = "auto"):
    q = {**cal.quality.to_dict(), "model_requested": requested}
    q.pop("model_choice", None)
    if figures is not None:
        q["model_choice"] = figures
    return replace(cal, model=chosen, quality=type(cal.quality).from_dict(q))


def test_held_back_criterion_and_its_figures(paper_run):
    cal = paper_run.calibration
    costs = {n: 1.0 + k for k, n in enumerate(cal.quality.candidates)}
    held = _with_choice(cal, "axis", {"criterion": "held-back heading", "chosen": "axis", "by_bic": "axis",
                                      "default": "full-accel", "heading_cost_deg": costs, "pair_interval_s": 0.5})
    html = _candidates_html(held)
    verdicts = _verdicts(html)
    assert verdicts["axis"] == "chosen (agrees best with the gyro on held-back samples)"
    assert verdicts["full-accel"] == "not chosen (held-back heading criterion)"
    assert "held-back heading (lower is better)" in html and 'data-key="candidate_axis_heading_cost_deg"' in html
    assert "without it, full-accel" in _note(html)
    # full-accel refused (its rotation did not hold up): the lowest BIC, and the others lost on BIC
    bic_rule = _with_choice(cal, "axis", {"criterion": "full-accel first, then BIC", "chosen": "axis"})
    verdicts = _verdicts(_candidates_html(bic_rule))
    assert verdicts["axis"] == "chosen (lowest BIC)" and verdicts["sphere"] == "not chosen (BIC)"
    assert "held-back heading" not in _candidates_html(bic_rule).split("<p")[0]   # no criterion column
    # asked for by name: no choice was made, and the page says so
    named = _with_choice(cal, "full", None, requested="full")
    assert _verdicts(_candidates_html(named))["full"] == "chosen (asked for: --model full)"
    assert _note(_candidates_html(named)) == "--model full: fitted as asked, no choice made."
    # a record naming another model than the one handed out says nothing of it
    stale = _with_choice(cal, "full", {"criterion": "full-accel first, then BIC", "chosen": "full-accel"})
    assert "no rule" in _note(_candidates_html(stale))


def test_identity_check_keeping_the_input_is_stated_after_the_choice(paper_run):
    """auto chose full by its rule, then the identity check kept the input as logged: the page says both, with the
    figures the check recorded, and marks full as the best fit, not as beaten on BIC (the dronekit extract's case)."""
    cal = paper_run.calibration
    check = {"scatter_fit_pct": 31.47, "scatter_identity_pct": 23.04, "gain": 1 - 31.47 / 23.04, "keep_input": True,
             "threshold": 0.0, "criterion": "field scatter"}
    kept = _with_choice(cal, "identity", {"criterion": "full-accel first, then BIC", "chosen": "full"})
    kept = replace(kept, quality=type(kept.quality).from_dict({**kept.quality.to_dict(), "identity_check": check}))
    html = _candidates_html(kept)
    verdicts = _verdicts(html)
    assert verdicts["full"] == "best fit (lowest BIC); input kept"
    assert verdicts["sphere"] == "not chosen (BIC)" and verdicts["axis"] == "not chosen (BIC)"
    note = _note(html)
    assert "no rule" not in note and "lowest BIC among those not refused" in note
    assert ("So auto chose full; then the identity check kept the input as logged: on held-back samples the full fit "
            "does not beat it by the field scatter criterion (field scatter 31.47 % fitted vs 23.04 % as logged)"
            in note)
    # the check did not keep the input: a record naming full says nothing of an identity handed out otherwise
    fitted = replace(kept, quality=type(kept.quality).from_dict({**kept.quality.to_dict(),
                                                                 "identity_check": {**check, "keep_input": False}}))
    assert "no rule" in _note(_candidates_html(fitted)) and "input kept" not in _candidates_html(fitted)
