"""A ``flight --report`` refusal page shows the figures that explain the refusal, as calibrate's refusal page does
(the old page was text only): the refused fit's attitude coverage and the models it scored with the prediction
against the limit, each captioned with what it shows."""

from __future__ import annotations

import html as htmllib
import re

from compasscal.cli.main import main
from _support.shared_data import shared_data


def _captions(html: str) -> dict[str, str]:
    return {name: htmllib.unescape(" ".join(re.sub(r"<[^>]+>", " ", text).split()))
            for text, name in re.findall(r"<figcaption>(.*?)\(<code>(\w+)\.png</code>\)</figcaption>", html, re.S)}


def test_a_refused_compass_page_has_the_coverage_and_the_scored_models(tmp_path):
    # compass 0 of this log is refused on its predicted heading error (2.06 deg) at a 1 deg limit
    rep = tmp_path / "rep"
    assert main(["flight", str(shared_data("logs/dronekit_la_log171.bin")), "--instance", "0",
                 "-o", str(tmp_path / "c.json"), "--report", str(rep), "--max-heading-error", "1.0"]) == 3
    html = (rep / "index.html").read_text()
    assert 'data-value="refused"' in html and html.count("<img ") == 2
    caps = _captions(html)
    assert set(caps) == {"coverage", "models"}
    assert "Attitude coverage of the refused fit" in caps["coverage"]
    assert "expected field direction (top) and of gravity (bottom) in body axes" in caps["coverage"]
    # the samples drawn are those the fit used (it left a disturbed segment out), and both cell counts are named
    assert re.search(r"\(\d+ samples, those the fit used\)", caps["coverage"]) and "of 100 equal-area cells" in \
        caps["coverage"]
    own = re.search(r"The fit's own measure: (\d+)% of its 80 field-direction cells", caps["coverage"])
    assert own is not None and f"attitude coverage {own.group(1)}%" in html      # the refusal's own figure
    pred = re.search(r"predicted heading error ([0-9.]+) deg > ([0-9.]+) deg", htmllib.unescape(html))   # the verdict box's figure
    assert pred is not None
    m = re.search(r"predicts ([0-9.]+) deg of heading error > the ([0-9.]+) deg limit", caps["models"])
    assert m is not None and abs(float(m.group(1)) - float(pred.group(1))) < 0.01 and m.group(2) == pred.group(2)
    assert "held-back residual of each" in caps["models"]


def test_a_refusal_without_a_fit_keeps_the_text_page(tmp_path):
    rep = tmp_path / "rep"
    # --model iron on a still log: refused before any fit is scored against the limit (flight/still.py)
    assert main(["flight", str(shared_data("logs/px4_sitl_tagged_params.ulg")), "-o", str(tmp_path / "c.json"),
                 "--model", "iron", "--report", str(rep)]) == 3
    html = (rep / "index.html").read_text()
    assert 'data-value="refused"' in html and "<img " not in html
