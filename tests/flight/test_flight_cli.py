"""``compasscal flight`` and ``simulate --scenario flight`` end to end, and apply / heading with the interference."""

from __future__ import annotations

import json

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.cli.main import main
from compasscal.flight import run_flight
from compasscal.flight.workflow import FlightRefused
from compasscal.io import write_table

from flight_helpers import real_log, simulate_flight


def test_simulate_fit_apply_heading(tmp_path, capsys):
    csv = tmp_path / "f.csv"
    assert main(["simulate", "--scenario", "flight", "-o", str(csv), "--seed", "1"]) == 0
    truth = json.loads((tmp_path / "f.truth.json").read_text())
    cal_path = tmp_path / "cal.json"
    assert main(["flight", str(csv), "-o", str(cal_path), "--date", "2026-06-01"]) == 0
    out = capsys.readouterr().out
    assert "model rotation + interference" in out and "held-back residual" in out
    cal = Calibration.load(cal_path)
    assert cal.interference["signal"] == "current" and cal.interference["units"] == "uT per A"
    assert np.linalg.norm(cal.offset - truth["offset_uT"]) < 0.6
    c_true = np.array(truth["interference"]["coefficients"])
    assert np.linalg.norm(np.array(cal.interference["coefficients"]) - c_true) < 0.05 * np.linalg.norm(c_true)
    applied = tmp_path / "applied.csv"
    assert main(["apply", str(cal_path), str(csv), "-o", str(applied)]) == 0
    data = np.genfromtxt(applied, delimiter=",", names=True)
    field = np.linalg.norm(np.column_stack([data["mx"], data["my"], data["mz"]]), axis=1)
    assert abs(np.median(field) - np.linalg.norm(truth["field_ned_uT"])) < 0.5
    assert main(["heading", str(csv), "--cal", str(cal_path), "--date", "2026-06-01", "--lat", "-35.36",
                 "--lon", "149.17"]) == 0


def test_apply_refuses_a_recording_without_the_signal(tmp_path, capsys):
    csv = tmp_path / "f.csv"
    main(["simulate", "--scenario", "flight", "-o", str(csv)])
    cal_path = tmp_path / "cal.json"
    main(["flight", str(csv), "-o", str(cal_path), "--date", "2026-06-01"])
    lines = csv.read_text().splitlines()
    (tmp_path / "nocur.csv").write_text("\n".join(",".join(ln.split(",")[:4]) for ln in lines) + "\n")
    capsys.readouterr()
    assert main(["apply", str(cal_path), str(tmp_path / "nocur.csv"), "-o", str(tmp_path / "x.csv")]) == 2
    assert "no current_a column" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


def test_bad_input_exit_codes(tmp_path, capsys):
    assert main(["flight", str(tmp_path / "missing.bin"), "-o", str(tmp_path / "c.json")]) == 2
    assert "no such file" in capsys.readouterr().err
    csv = tmp_path / "noatt.csv"
    csv.write_text("t,mx,my,mz\n0,1,2,3\n1,1,2,3\n2,1,2,3\n")
    assert main(["flight", str(csv), "-o", str(tmp_path / "c.json")]) == 2
    assert "no attitude columns" in capsys.readouterr().err
    assert main(["flight", str(csv), "-o", str(tmp_path / "c.json"), "--instance", "x"]) == 2


@pytest.mark.parametrize("scale", [1e300, 1e-300])
def test_readings_no_unit_explains_are_the_inputs_fault(tmp_path, capsys, scale):
    # the fuzz benchmark's case: a flight CSV's magnetometer scaled by 1e+-300 ended in a StopIteration or a
    # LinAlgError traceback (calibrate refused it in one line); now the same one-line refusal, exit 2, no file
    csv = tmp_path / "f.csv"
    assert main(["simulate", "--scenario", "flight", "-o", str(csv), "--seed", "2"]) == 0
    header, *rows = csv.read_text().splitlines()
    cols = header.split(",")
    mag = [cols.index(c) for c in ("mx_uT", "my_uT", "mz_uT")]
    scaled = []
    for row in rows:
        cells = row.split(",")
        for i in mag:
            cells[i] = repr(float(cells[i]) * scale)
        scaled.append(",".join(cells))
    csv.write_text(header + "\n" + "\n".join(scaled) + "\n")
    capsys.readouterr()
    out = tmp_path / "c.json"
    assert main(["flight", str(csv), "-o", str(out), "--date", "2026-06-01", "--model", "rotation"]) == 2
    err = capsys.readouterr().err
    assert "median magnitude" in err and "unit or scaling problem" in err and "Traceback" not in err
    assert not out.exists()


def test_instance_all_on_dronekit(tmp_path, capsys):
    log = real_log("dronekit_la_log171.bin")
    out = tmp_path / "cals"
    assert main(["flight", str(log), "--instance", "all", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "compasses 1 and 2" in text and "trust compass" in text
    # the assumed term (the logged yaw's mean error) printed apart from the prediction, once per compass calibrated
    # (worded per model: compasses 0, 1 and 2 fit no rotation, so it is said not to move their heading)
    assert text.count("the mean error of the logged yaw") == 3
    # compass 0 (ArduCopter 3.3, COMPASS_ORIENT 38: no rotation can be composed with it) chose rotation +
    # interference, which export then refused; the rotation is no candidate now, named with why, and the best model
    # the firmware takes (iron; iron + interference since the model choice weighs each held-back fold by its own
    # training coverage and Huber weights are left to heavy-tailed residuals) is calibrated: predicted 1.84 deg
    # (2.06 for iron, 2.81 with the plain jackknife, refused at the default 2.5; a judging log: measured, not tuned)
    assert "compass 0: model iron" in text and "compass 0: refused" not in text
    assert "is not a candidate: the firmware cannot take its parameters: COMPASS_ORIENT 38" in text
    predicted = {}
    for i in (0, 1, 2):
        cal = Calibration.load(out / f"instance{i}.json")
        assert cal.units == "mgauss" and cal.metadata["flight"]["instance"] == i
        predicted[i] = cal.quality["predicted_heading_error_deg"]["level"]
        assert predicted[i] <= 2.5
    # compass 2 predicted 3.5 deg while the crash's last seconds (the vehicle lying inverted) stayed in its fit;
    # with them left out it is calibrated at the default limit. A limit between the compasses' predictions refuses
    # those above it by name and writes no file for them
    limit = 0.5 * (min(predicted.values()) + max(predicted.values()))
    above = [i for i in predicted if predicted[i] > limit]
    again = tmp_path / "again"
    assert main(["flight", str(log), "--instance", "all", "--max-heading-error", f"{limit:.3f}", "-o", str(again)]) == 0
    text = capsys.readouterr().out
    for i in predicted:
        assert (f"compass {i}: refused" in text) == (i in above)
        assert (again / f"instance{i}.json").exists() == (i not in above)


def test_a_compass_above_the_limit_exits_3_with_the_reason(tmp_path, capsys):
    # compass 2 predicts 1.7 deg (it predicted 3.5 and was refused at the default 2.5 while the crash's end
    # stayed in its fit): a limit of 1 deg refuses it
    log = real_log("dronekit_la_log171.bin")
    assert main(["flight", str(log), "--instance", "2", "--max-heading-error", "1", "-o", str(tmp_path / "c.json")]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "predicted heading error" in err[0] and "--max-heading-error" in err[0]
    assert not (tmp_path / "c.json").exists()
    with pytest.raises(FlightRefused) as exc:
        run_flight(log, instances=2, max_heading_error_deg=1.0)
    reason = exc.value.reason
    assert reason["kind"] == "predicted_heading_error" and reason["predicted_deg"] > reason["limit_deg"] == 1.0


def test_stationary_log_exit_3(tmp_path, capsys):
    # a still log gets the offsets-only still fit (tests/flight/test_still_cli.py); a model it cannot determine is
    # refused
    assert main(["flight", str(real_log("px4_sitl_tagged_params.ulg")), "-o", str(tmp_path / "c.json"),
                 "--model", "iron"]) == 3
    assert "barely turned" in capsys.readouterr().err
    assert not (tmp_path / "c.json").exists()


def test_report_and_euler_csv(tmp_path, capsys):
    """A CSV with roll/pitch/yaw in degrees instead of quaternions; the --report page and its figures."""
    log, _ = simulate_flight(seed=8, duration_s=240.0)
    m = log.mags[0]
    ypr = log.attitude.as_euler("ZYX", degrees=True)
    write_table(tmp_path / "e.csv", {"t": m.t_s, "mx_uT": m.field[:, 0], "my_uT": m.field[:, 1],
                                     "mz_uT": m.field[:, 2], "roll": ypr[:, 2], "pitch": ypr[:, 1],
                                     "yaw": ypr[:, 0], "lat": np.full(m.t_s.size, -35.36),
                                     "lon": np.full(m.t_s.size, 149.17), "alt_m": np.full(m.t_s.size, 600.0),
                                     "current_a": log.current_a.values}, precision=10)
    report = tmp_path / "rep"
    assert main(["flight", str(tmp_path / "e.csv"), "-o", str(tmp_path / "c.json"), "--date", "2026-06-01",
                 "--report", str(report)]) == 0
    page = (report / "index.html").read_text()
    assert "Compass 0" in page and "held-back" in page
    assert (report / "field_0.png").stat().st_size > 1000 and (report / "residual_0.png").exists()


def test_instance_all_with_every_compass_refused_is_a_refusal(tmp_path, capsys):
    """No compass of a three-compass log within the heading limit asked for: a refusal of the data (exit 3), as with
    one compass, naming each compass's reason -- not exit 2, which says the user typed something wrong."""
    out = tmp_path / "cals"
    assert main(["flight", str(real_log("dronekit_la_log171.bin")), "--instance", "all", "--max-heading-error",
                 "0.01", "-o", str(out)]) == 3
    err = capsys.readouterr().err
    assert "no compass could be calibrated" in err and all(f"compass {i}:" in err for i in range(3))
    assert not out.exists()
