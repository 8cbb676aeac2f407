"""A calibration made from a log is axes-checked against a CSV of the same sensor, as a CSV's is (review of the
axes check: a DataFlash calibration fitted with --axes flu applied to a CSV of the log's readings without it was
calibrated silently, every sample wrong). A log's reader and a CSV's writer need not give the same axes, so across
the two a different mapping is one warning naming both mappings and the fix; a table ``compasscal extract`` wrote is
the log's (or the CSV's) readings mapped with its sidecar's mapping, judged relative to that source and refused like
the source itself (referee: extract --axes y,z,x, calibrate the table, apply on it was refused with advice to map it a
second time, which then passed); a live MAVLink stream is judged as a tlog (one reader)."""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import numpy as np
import pytest

from compasscal.cli.common import require_same_axes
from compasscal.cli.main import main
from compasscal.core.errors import InputError
from compasscal.io import read_recording, write_table
from compasscal.simulation import simulate
from _support.cli_errors import run_told
from _support.log_writers import write_dataflash

MAPPED = "fitted to readings mapped with --axes flu --accel-axes flu"


@pytest.fixture(scope="module")
def log_and_csv(tmp_path_factory):
    """(a DataFlash log of a full rotation, a CSV of its readings as the reader gives them, the log's calibration
    fitted with --axes flu)."""
    folder = tmp_path_factory.mktemp("across")
    sim = simulate(800, motion="sphere", noise_std=0.3, seed=11).recording
    log, _ = write_dataflash(folder / "log.bin", {0: sim.mag * 10.0}, {"COMPASS_DEV_ID": 1.0})  # uT -> mGauss
    rec = read_recording(log)
    csv = folder / "log_readings.csv"
    write_table(csv, {"t": rec.t_s, "mx_mG": rec.mag[:, 0], "my_mG": rec.mag[:, 1], "mz_mG": rec.mag[:, 2]})
    cal = folder / "log_cal.json"
    assert main(["calibrate", str(log), "--axes", "flu", "--no-accel", "--model", "full", "--max-heading-error", "90",
                 "-q", "-o", str(cal)]) == 0
    return log, csv, cal


_run = run_told


@pytest.mark.parametrize("verb", ["apply", "heading"])
def test_a_log_calibration_on_a_csv_mapped_otherwise_is_warned(log_and_csv, tmp_path, capsys, verb):
    log, csv, cal = log_and_csv
    argv = ["apply", str(cal), str(csv)] if verb == "apply" else ["heading", "--cal", str(cal), str(csv)]
    code, err = _run(argv + ["-o", str(tmp_path / "out.csv")], capsys)
    said = [line for line in err.splitlines() if MAPPED in line]
    assert code == 0 and len(said) == 1, err
    assert "(dataflash readings then csv)" in said[0] and "pass --axes flu --accel-axes flu" in said[0]
    code, err = _run(argv + ["--axes", "flu", "-o", str(tmp_path / "out2.csv")], capsys)
    assert code == 0 and MAPPED not in err


def test_the_log_itself_is_still_refused(log_and_csv, tmp_path, capsys):
    log, _, cal = log_and_csv
    code, err = _run(["apply", str(cal), str(log), "-o", str(tmp_path / "out.csv")], capsys)
    assert code == 2 and MAPPED in _error(err) and not (tmp_path / "out.csv").exists()


def test_an_extracted_table_is_judged_relative_to_its_log(log_and_csv, tmp_path, capsys):
    """extract --axes flu writes the log already mapped: the log's calibration applies to it as it is; --axes flu
    again maps it twice: refused, the fix in the table's terms (the identity)."""
    log, _, cal = log_and_csv
    table = tmp_path / "extracted.csv"
    assert main(["extract", str(log), "--axes", "flu", "-o", str(table)]) == 0
    for verb in (["apply", str(cal), str(table)], ["heading", "--cal", str(cal), str(table)]):
        code, err = _run(verb + ["-o", str(tmp_path / "out.csv")], capsys)
        assert code == 0 and MAPPED not in err, err
        out = tmp_path / "twice.csv"
        code, err = _run(verb + ["--axes", "flu", "-o", str(out)], capsys)
        last = _error(err)
        assert code == 2 and MAPPED in last and "relative to the recording the table was extracted from" in last, err
        assert "drop --axes and --accel-axes (the table is mapped already)" in last and not out.exists()
    # the same reading by the calibrated samples: the table as extracted equals the log read with --axes flu
    assert main(["apply", str(cal), str(table), "-o", str(tmp_path / "table.csv")]) == 0
    assert main(["apply", str(cal), str(log), "--axes", "flu", "-o", str(tmp_path / "log.csv")]) == 0
    a = np.genfromtxt(tmp_path / "table.csv", delimiter=",", names=True)
    b = np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True)
    np.testing.assert_allclose([a["mx"], a["my"], a["mz"]], [b["mx"], b["my"], b["mz"]], atol=1e-3)


@pytest.mark.parametrize("source", ["csv", "log"])
def test_a_table_extracted_with_a_mapping_takes_its_own_calibration(log_and_csv, tmp_path, capsys, source):
    """Extracted with a non-symmetric mapping (y,z,x) and calibrated as a table: apply and heading on that table are
    accepted as it is; the mapping given again (which maps it twice) is refused, the fix being to drop it."""
    if source == "csv":
        rec = simulate(800, motion="sphere", noise_std=0.3, seed=3).recording
        origin = tmp_path / "origin.csv"
        write_table(origin, {"t": rec.t_s, "mx": rec.mag[:, 0], "my": rec.mag[:, 1], "mz": rec.mag[:, 2],
                             "ax": rec.accel_mps2[:, 0], "ay": rec.accel_mps2[:, 1], "az": rec.accel_mps2[:, 2]})
    else:
        origin = log_and_csv[0]
    table, cal = tmp_path / "yzx.csv", tmp_path / "yzx.json"
    assert main(["extract", str(origin), "--units", "uT" if source == "csv" else "mgauss", "--axes", "y,z,x",
                 "-o", str(table)]) == 0
    fit = ["--no-accel", "--model", "full", "--max-heading-error", "90"] if source == "log" else []
    assert main(["calibrate", str(table), *fit, "-q", "-o", str(cal)]) == 0
    for verb in (["apply", str(cal), str(table)], ["heading", "--cal", str(cal), str(table)]):
        code, err = _run(verb + ["-o", str(tmp_path / "once.csv")], capsys)
        assert code == 0 and "fitted to readings mapped" not in err, err
        code, err = _run(verb + ["--axes", "y,z,x", "-o", str(tmp_path / "twice.csv")], capsys)
        assert code == 2 and "drop --axes and --accel-axes" in _error(err), err
        assert not (tmp_path / "twice.csv").exists()


def _error(err: str) -> str:
    """The one error line of a refused command."""
    (line,) = [line for line in err.splitlines() if ": error: " in line]
    return line


def _args(axes=None) -> argparse.Namespace:
    return argparse.Namespace(mag_axes=axes, accel_axes=None)


def test_a_live_mavlink_calibration_is_judged_as_a_tlog():
    cal = SimpleNamespace(metadata={"provenance": {"source_format": "mavlink", "axes": {"mag": "flu", "accel": "flu"}}})
    with pytest.raises(InputError, match="which makes every calibrated sample wrong"):
        require_same_axes(cal, _args(), "tlog")
    require_same_axes(cal, _args("flu"), "tlog")
    with pytest.warns(UserWarning, match="mavlink readings then csv"):
        require_same_axes(cal, _args(), "csv")


def test_the_provenance_records_the_readers_axes_apart_from_the_mapping(log_and_csv):
    """reader_axes is what the DataFlash reader gives (body FRD after COMPASS_ORIENT), the mapping --axes flu
    applied after it is ``axes``: the file recorded the mapping as the reader's (``{"mag": "x,-y,-z", ...}``)."""
    import json

    prov = json.loads(log_and_csv[2].read_text())["provenance"]
    assert (prov["source_format"], prov["reader_axes"]) == ("dataflash", "frd")
    assert prov["axes"] == {"mag": "flu", "accel": "flu"}
