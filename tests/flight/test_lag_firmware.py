"""The magnetometer delay the firmware applies (``flight.lag.firmware_mag_delay_s``): from the log's parameters, the
figures of ArduPilot's EKF source (EKF1 msecMagDelay(40), EKF2/EKF3 magDelay_ms = 60) and PX4's EKF2_MAG_DELAY."""

from __future__ import annotations

import warnings

import pytest

from compasscal.flight.lag import firmware_mag_delay_s
from compasscal.io import read_log

from flight_helpers import real_log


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


@pytest.mark.parametrize("name, delay_s", [("dronekit_la_log171.bin", 0.040), ("arduplane_423_center_0003.bin", 0.060),
                                           ("px4_esc_status_log.ulg", 0.0)])
def test_the_shared_logs_firmware_delay(name, delay_s):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = read_log(real_log(name), flight=True)
    assert firmware_mag_delay_s(str(log.firmware), log.parameters)[0] == pytest.approx(delay_s)
