"""Calibration files are users' files: one written before compasscal recorded the inputs of ArduPilot's
COMPASS_SCALEn check (provenance ``scale_parameters``) is read by ``apply``, ``heading`` and ``export`` as before,
or refused in one line where its missing key would make the output wrong. The old file is made from one this version
writes (a DataFlash log's calibration) by deleting the key. Also: ``calibrate``'s "keep the input as it is" result
(model ``identity``) is a file every verb reads."""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest
from _support.ardupilot_scale import correct_field
from _support.log_writers import write_dataflash

from compasscal.cli.main import main
from compasscal.data.calibration import Calibration
from compasscal.data.provenance import provenance_from_recording
from compasscal.io import read_recording

OFS = np.array([40.0, -25.0, 110.0])
#: one compass whose COMPASS_SCALE (in 0.85..1.4) the firmware applies
PARAMS = {**{f"COMPASS_OFS_{a}": v for a, v in zip("XYZ", OFS)},
          **{f"COMPASS_DIA_{a}": v for a, v in zip("XYZ", (1.02, 0.97, 1.01))},
          **{f"COMPASS_ODI_{a}": v for a, v in zip("XYZ", (0.01, -0.02, 0.015))},
          "COMPASS_SCALE": 1.1, "COMPASS_DEV_ID": 97539.0}
FIELD = 500.0            # mGauss, |raw - hard iron| of the readings
#: heading's field checks at their widest: no sample of these synthetic readings is disturbed
OPEN_CHECKS = ["--field-tolerance-pct", "1000", "--dip-tolerance-deg", "90"]


def raw_readings(n: int = 600, seed: int = 5) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return FIELD * d / np.linalg.norm(d, axis=1, keepdims=True) - OFS


@pytest.fixture()
def files(tmp_path):
    """(log, {model: (current file, old file)}) for a fitted ('full') and an 'identity' calibration of the log."""
    log, _ = write_dataflash(tmp_path / "log.bin", {0: raw_readings()}, PARAMS, accel=(0.0, 0.0, -9.80665))
    prov = provenance_from_recording(read_recording(log))
    assert "scale_parameters" in prov
    out = {}
    for model, offset in (("full", -OFS), ("identity", np.zeros(3))):
        current, old = tmp_path / f"{model}.json", tmp_path / f"{model}_old.json"
        Calibration(offset=offset, matrix=np.eye(3), field_strength=FIELD, units="mgauss", model=model,
                    metadata={"provenance": prov}).save(current)
        doc = json.loads(current.read_text(encoding="utf-8"))
        del doc["provenance"]["scale_parameters"]
        old.write_text(json.dumps(doc), encoding="utf-8")
        out[model] = (current, old)
    return log, out


def run(argv, capsys) -> tuple[int, str]:
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    return rc, capsys.readouterr().err


def rows(path) -> list[list[str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.reader(f))


@pytest.mark.parametrize("model", ["full", "identity"])
def test_apply_and_heading_read_an_old_file_as_the_current_one(files, tmp_path, capsys, model):
    log, cals = files
    outputs = []
    for cal in cals[model]:
        applied, heading = tmp_path / f"{cal.stem}.csv", tmp_path / f"{cal.stem}_heading.csv"
        assert run(["apply", cal, log, "-o", applied], capsys)[0] == 0
        # random field directions under a level accelerometer, not a recording: without the site (whose dip they do
        # not have) and with the field checks opened, heading refuses nothing; the two files' outputs are compared
        assert run(["heading", "--cal", cal, log, "-o", heading, *OPEN_CHECKS], capsys)[0] == 0
        outputs.append((rows(applied), rows(heading)))
    assert outputs[0] == outputs[1] and len(outputs[0][0]) > 500


def test_export_of_an_old_fitted_file_writes_the_same_parameters_and_says_what_it_cannot_check(files, tmp_path,
                                                                                              capsys):
    _, cals = files
    current, old = cals["full"]
    assert run(["export", current, "--format", "ardupilot", "-o", tmp_path / "new.param"], capsys)[0] == 0
    with pytest.warns(UserWarning) as caught:   # the CLI's warnings, as the user sees them on stderr
        rc, _ = run(["export", old, "--format", "ardupilot", "-o", tmp_path / "old.param"], capsys)
    assert rc == 0

    def values(path):
        return [line for line in path.read_text(encoding="utf-8").splitlines() if not line.startswith("#")]
    assert values(tmp_path / "old.param") == values(tmp_path / "new.param")
    said = [str(w.message) for w in caught if "written before compasscal recorded COMPASS_SCALEn" in str(w.message)]
    assert len(said) == 1 and "not checked; calibrate the log again with this version" in said[0]


def test_export_of_an_old_identity_file_is_refused_in_one_line_where_it_would_drop_the_scale(files, tmp_path, capsys):
    _, cals = files
    current, old = cals["identity"]
    # the current file restates the vehicle's calibration as the firmware applies it, COMPASS_SCALE 1.1 included:
    # the written parameters give the field the vehicle computed, up to the one factor that scales it to the site's
    assert run(["export", current, "--format", "ardupilot", "-o", tmp_path / "new.param"], capsys)[0] == 0
    text = (tmp_path / "new.param").read_text(encoding="utf-8")
    written = {k: float(v) for k, v in re.findall(r"^(COMPASS_\w+),(\S+)$", text, flags=re.M)}
    strength = float(re.search(r"field strength (\S+) mGauss", text)[1])
    raw = raw_readings(50, seed=6)
    ratio = correct_field(raw, {**PARAMS, **written}, 0) / correct_field(raw, PARAMS, 0)
    # float64 through the .param text's ~9 significant digits; without the scale the ratio would be 1.1x smaller
    np.testing.assert_allclose(ratio, strength / FIELD, rtol=1e-6)
    # the old file cannot know COMPASS_SCALE: writing its matrix without it would shrink the vehicle's field 1.1x
    rc, err = run(["export", old, "--format", "ardupilot", "-o", tmp_path / "old.param"], capsys)
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert rc == 2 and len(errors) == 1 and not (tmp_path / "old.param").exists()
    assert "written before compasscal recorded COMPASS_SCALEn" in errors[0]
    assert errors[0].endswith("keep the vehicle's parameters as they are, or calibrate the log again with this version")
