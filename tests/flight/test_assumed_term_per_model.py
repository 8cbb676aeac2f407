"""The flight's assumed term (the logged yaw's mean error) is worded per model: it maps into the fitted rotation
about the vertical only where the model fits one; a model without a rotation is not said to carry it."""

from __future__ import annotations

import pytest

from compasscal.cli.main import main


@pytest.mark.parametrize("model, assumed", [("rotation", True), ("offsets", False), ("iron", False)])
def test_the_printed_assumed_term_fits_the_model(tmp_path, capsys, model, assumed):
    csv = tmp_path / "f.csv"
    assert main(["simulate", "--scenario", "flight", "-o", str(csv)]) == 0
    capsys.readouterr()
    assert main(["flight", str(csv), "-o", str(tmp_path / "c.json"), "--date", "2026-06-01", "--model", model]) == 0
    text = capsys.readouterr().out
    assert f"model {model}" in text
    assert ("maps into the fitted rotation about the vertical" in text) == assumed
    assert ("assumed, not predicted: the mean error of the logged yaw" in text) == assumed
    if not assumed:
        assert f"not assumed: the mean error of the logged yaw (the attitude reference) would map into a rotation " \
               f"about the vertical, which the {model} model does not fit" in text
