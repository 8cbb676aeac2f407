"""A still flight's assumed field-model term names the model the fit used and the error model applied (stop 39:
the PX4 SITL log, 2022, fitted against IGRF-14, quoted the "WMM2025 error model" as if WMM2025 were used)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from compasscal.flight.still import FIELD_MODEL_ERROR_NT, assumed_terms



def _label(model: str) -> str:
    terms = assumed_terms(np.array([0.2, 0.02, 0.4]), Rotation.identity(), "gauss", field_model=model)["terms"]
    (term,) = [t["term"] for t in terms if t["term"].startswith("the field model's error")]
    return term


def test_each_model_names_itself_and_the_error_model_applied():
    values = "X/Y/Z " + "/".join(f"{v:g}" for v in FIELD_MODEL_ERROR_NT) + " nT rms"
    igrf = _label("igrf14")
    assert igrf.startswith("the field model's error (IGRF-14, which publishes no error model: WMM2025's stands")
    assert values in igrf and ";" not in igrf     # the summary joins terms with "; "
    assert _label("wmm2025").startswith("the field model's error (WMM2025, its error model")
    assert "WMMHR2025, with WMM2025's X/Y/Z error model" in _label("wmmhr2025")


def test_the_sitl_flight_fitted_with_igrf_says_so():
    from _support.shared_data import shared_data    # skips without ../shared/data, fails under CI
    from compasscal.flight import run_flight
    result = run_flight(str(shared_data("logs/px4_sitl_tagged_params.ulg")))
    (fit,) = [r.fit for r in result.compasses.values()]
    terms = [t["term"] for t in fit.assumed["terms"]]
    assert any(t.startswith("the field model's error (IGRF-14,") for t in terms), terms
    assert not any("(WMM2025 error model" in t for t in terms)
