"""A refusal page's coverage map draws the samples the refused fit used (not those it left out as disturbed) and
names both cell counts: the map's and the fit's own coverage measure's (simulated flight, a known disturbance)."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.flight.fit import prepare_samples
from compasscal.flight.scoring import N_CELLS
from compasscal.flight.still import fit_any
from compasscal.flight.workflow import FlightRefused, check_heading_error
from compasscal.quality.figures import COVERAGE_CELLS
from compasscal.report.flight_refusal import refusal_figures

from compasscal.flight import simulated_log
from compasscal.simulation.flight import simulate_flight


def test_the_refusal_map_draws_the_fitted_samples_and_names_both_cell_counts():
    # a magnet's 15 uT for 15 s of a 300-s flight: the fit leaves that segment out as disturbed
    flight, _ = simulate_flight(seed=1, duration_s=300.0, interference_ut_at_40a=30.0)
    log = simulated_log(flight)
    mag = log.mags[0]
    mag.field[(mag.t_s > 200) & (mag.t_s < 215)] += 15.0 * np.array([0.6, -0.64, 0.48])
    samples = prepare_samples(log, 0)
    fit = fit_any(samples)
    assert fit.n_samples < samples.t_s.size               # the disturbed segment was left out
    with pytest.raises(FlightRefused) as err:             # a limit below any prediction: refused
        check_heading_error(fit, 0, 1e-6, samples)
    assert err.value.samples.t_s.size == fit.n_samples
    assert not ((err.value.samples.t_s > 201) & (err.value.samples.t_s < 214)).any()
    cov = next(f for f in refusal_figures(err.value) if f.name == "coverage")
    assert f"({fit.n_samples} samples, those the fit used)" in cov.caption
    assert f"of {COVERAGE_CELLS} equal-area cells" in cov.caption and f"of its {N_CELLS} field-direction" in cov.caption
