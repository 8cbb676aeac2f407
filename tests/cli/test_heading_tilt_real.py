"""``heading`` on a real flight log takes its tilt from the logged attitude (referee refd H1): the dronekit
ArduCopter log 171, compass 0, calibrated in flight, against the log's own yaw (ATT).

A judging recording (benchmarks/real/manifest.toml): no threshold rests on it; the checks compare the two tilt
sources on the same calibration and that the stated uncertainty of --tilt accel is the size of its real error.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from _support.shared_data import shared_data

from compasscal.cli.main import main
from compasscal.geometry.attitude import wrap180
from compasscal.io import read_log


@pytest.fixture(scope="module")
def dronekit(tmp_path_factory):
    log = shared_data("logs/dronekit_la_log171.bin")
    out = tmp_path_factory.mktemp("dk")
    assert main(["flight", str(log), "--instance", "0", "-o", str(out / "cal.json"), "-q"]) == 0
    return log, out


def heading_run(log, out, tilt: list[str], capsys):
    table = out / f"h{len(tilt)}.csv"
    capsys.readouterr()
    assert main(["heading", str(log), "--instance", "0", "--cal", str(out / "cal.json"), *tilt,
                 "-o", str(table), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    return np.genfromtxt(table, delimiter=",", names=True), summary


def logged_yaw_deg(log, t_s):
    rec = read_log(log).recording(0, warn=False)
    att = read_log(log).attitude
    t = t_s + rec.metadata["t0_us"] * 1e-6
    R = att.R_body_to_ned.as_matrix()
    yaw = np.degrees(np.unwrap(np.arctan2(R[:, 1, 0], R[:, 0, 0])))
    return np.degrees(np.angle(np.exp(1j * np.radians(np.interp(t, att.t_s, yaw)))))


def test_the_logged_attitude_is_the_default_and_accel_states_what_it_costs(dronekit, capsys):
    log, out = dronekit
    auto, auto_summary = heading_run(log, out, [], capsys)
    accel, accel_summary = heading_run(log, out, ["--tilt", "accel"], capsys)
    assert auto_summary["tilt"] == "attitude" and any("--tilt attitude" in n for n in auto_summary["notes"])
    yaw = logged_yaw_deg(log, auto["t"])
    # undisturbed samples within the attitude's span (outside it no tilt: NaN headings, flagged unreliable)
    still = (auto["disturbed"] == 0) & np.isfinite(auto["heading_true_deg"])
    err_auto = wrap180(auto["heading_true_deg"] - yaw)[still]
    err_accel = wrap180(accel["heading_true_deg"] - yaw)[still]
    rms_auto, rms_accel = (float(np.sqrt(np.mean(e ** 2))) for e in (err_auto, err_accel))
    assert rms_auto < rms_accel / 2, (rms_auto, rms_accel)
    # before: --tilt accel (then the default) stated 2.3 deg against ~24 deg RMS from the logged yaw
    stated = accel_summary["heading_true_uncertainty_deg"]
    assert stated > rms_accel / 2, (stated, rms_accel)
    assert any(w.startswith("--tilt accel:") for w in accel_summary["warnings"])
