"""The magnetometer delay the firmware applies (``flight.lag_firmware``): from the log's parameters, the figures of
ArduPilot's EKF source (EKF1 msecMagDelay(40), EKF2/EKF3 magDelay_ms = 60) and PX4's EKF2_MAG_DELAY; the fit at it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from compasscal.flight import run_flight
from compasscal.flight.fit import fit_flight, prepare_samples
from compasscal.flight.lag import firmware_mag_delay_s, lag_heading_error_deg
from compasscal.io import read_log

from flight_helpers import real_log, simulate_flight


@pytest.mark.parametrize("params, delay_s", [
    ({"AHRS_EKF_TYPE": 3.0, "EK3_ENABLE": 1.0}, 0.060),
    ({"AHRS_EKF_TYPE": 2.0, "EK2_ENABLE": 1.0}, 0.060),
    # SITL's own attitude (AHRS_EKF_TYPE 10): the EKF enabled beside it is the one fusing the compass
    ({"AHRS_EKF_TYPE": 10.0, "EK2_ENABLE": 1.0, "EK3_ENABLE": 0.0}, 0.060),
    # ArduCopter 3.3: no AHRS_EKF_TYPE, EKF1's EKF_* parameters
    ({"EKF_MAG_NOISE": 0.05, "EKF_MAG_CAL": 3.0}, 0.040),
])
def test_ardupilot_ekf_delay_from_the_parameters(params, delay_s):
    got, why = firmware_mag_delay_s("ardupilot", params)
    assert got == pytest.approx(delay_s) and "EKF" in why


def test_ardupilot_without_an_ekf_and_unknown_firmware_apply_none():
    assert firmware_mag_delay_s("ardupilot", {"COMPASS_OFS_X": 1.0})[0] == 0.0
    assert firmware_mag_delay_s(None, {"EKF2_MAG_DELAY": 30.0})[0] == 0.0


def test_px4_takes_ekf2_mag_delay_in_ms_only_when_ekf2_runs():
    assert firmware_mag_delay_s("px4", {"EKF2_MAG_DELAY": 25.0, "SYS_MC_EST_GROUP": 2})[0] == pytest.approx(0.025)
    # attitude_estimator_q / LPE (SYS_MC_EST_GROUP 1) model no magnetometer delay
    assert firmware_mag_delay_s("px4", {"EKF2_MAG_DELAY": 25.0, "SYS_MC_EST_GROUP": 1})[0] == 0.0


@pytest.mark.parametrize("name, delay_s, source", [
    ("dronekit_la_log171.bin", 0.040, "EKF1"),                 # ArduCopter 3.3: EKF_* parameters only
    ("arduplane_423_center_0003.bin", 0.060, "EKF3"),
    ("arduplane_sitl_vtol.tlog", 0.060, "EKF2"),               # a tlog's PARAM_VALUEs; AHRS_EKF_TYPE 10 (SITL)
    ("px4_esc_status_log.ulg", 0.0, "EKF2_MAG_DELAY"),         # EKF2 with EKF2_MAG_DELAY 0 as logged
    ("px4_sitl_tagged_params.ulg", 0.0, "EKF2_MAG_DELAY"),
    ("px4_sample.ulg", 0.0, "without EKF2"),                   # SYS_MC_EST_GROUP 1: LPE / attitude_estimator_q
])
def test_the_shared_logs_firmware_delay(name, delay_s, source):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = read_log(real_log(name), flight=True)
    got, why = firmware_mag_delay_s(str(log.firmware), log.parameters)
    assert got == pytest.approx(delay_s) and source in why


def test_an_ardupilot_ekf_type_without_its_table_entry_falls_back_to_the_enabled_ekf():
    # AHRS_EKF_TYPE 0 (DCM, no EKF as primary) with EKF3 enabled: EKF3 still runs and fuses the compass
    assert firmware_mag_delay_s("ardupilot", {"AHRS_EKF_TYPE": 0.0, "EK3_ENABLE": 1.0})[0] == pytest.approx(0.060)
    # nothing enabled and no EKF1 parameters: no delay, and said so
    got, why = firmware_mag_delay_s("ardupilot", {"AHRS_EKF_TYPE": 0.0, "EK2_ENABLE": 0.0, "EK3_ENABLE": 0.0})
    assert got == 0.0 and "no ArduPilot EKF" in why


def test_a_fit_at_the_firmware_delay_is_the_fit_at_that_lag_and_still_measures_the_lag():
    log, truth = simulate_flight(seed=4)           # true lag 47 ms
    samples = prepare_samples(log, 0)
    at_fw = fit_flight(samples, firmware_lag_s=0.060)
    given = fit_flight(samples, lag_s=0.060)
    measured = fit_flight(samples)
    # the parameters are those fitted against the field 60 ms back; the lag reported is the one measured
    assert at_fw.fitted_lag_s == 0.060 and given.fitted_lag_s == 0.060
    np.testing.assert_allclose(at_fw.offset, given.offset, rtol=0, atol=1e-9)
    np.testing.assert_allclose(at_fw.W, given.W, rtol=0, atol=1e-12)
    assert at_fw.lag_s == measured.lag_s and at_fw.lag["estimated"]
    assert abs(at_fw.lag_s - truth.lag_s) < 0.010
    assert any("60 ms before each reading" in n for n in at_fw.notes)


def test_run_flight_fits_an_ardupilot_log_at_its_ekf_delay():
    # ArduCopter 3.3 (EKF1, 40 ms); the lag measured on compass 1 is about 46 ms: only what lies beyond the EKF's
    # own delay is a heading cost
    res = run_flight(real_log("dronekit_la_log171.bin"), instances=1)
    c = res.compasses[1]
    assert c.fit.fitted_lag_s == pytest.approx(0.040)
    assert 0.030 < c.fit.lag_s < 0.070
    q = c.calibration.quality
    assert q["mag_lag_s"] == pytest.approx(-c.fit.lag_s)
    assert q["lag_heading_error_deg"] == pytest.approx(lag_heading_error_deg(c.samples, c.fit.lag_s - 0.040))


def test_run_flight_fits_a_px4_log_at_its_measured_lag():
    # PX4 takes the lag as EKF2_MAG_DELAY (the export): its fit is not moved to the logged EKF2_MAG_DELAY (0 here)
    res = run_flight(real_log("px4_esc_status_log.ulg"))
    fit = res.compasses[0].fit
    assert "fitted_at_s" not in fit.lag and fit.fitted_lag_s == fit.lag_s
    assert not any("before each reading" in n for n in fit.notes)
