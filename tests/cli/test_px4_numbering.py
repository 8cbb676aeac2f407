"""One compass numbering for every command on a PX4 log: sensor_mag's instances (the sensors CAL_MAGn calibrate).
On px4_sitl_tagged_params.ulg `flight --instance 1` said "no compass instance 1 (the log has 0)" (it counted only
vehicle_magnetometer, which logs sensor 0) while `extract --instance 1` read sensor_mag instance 1."""

from compasscal.cli.main import main
from _support.shared_data import shared_data


def test_flight_and_extract_number_px4_compasses_alike(tmp_path, capsys):
    log = shared_data("logs/px4_sitl_tagged_params.ulg")
    assert main(["extract", str(log), "--instance", "1", "-o", str(tmp_path / "m1.csv"), "-q"]) == 0
    capsys.readouterr()
    # instance 1 is there, logged at 1 Hz only: refused for too few samples, not as a compass the log lacks
    assert main(["flight", str(log), "--instance", "1", "-o", str(tmp_path / "f1.json")]) == 3
    err = capsys.readouterr().err
    assert "no compass instance" not in err and "compass 1 needs at least" in err
    assert not (tmp_path / "f1.json").exists()
