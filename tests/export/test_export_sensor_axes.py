"""The C header and the MATLAB script of a calibration fitted with ``--axes`` act on the sensor's raw readings.

A firmware (or magcal) is given the chip's readings, not the CSV mapped into FRD, so what is written is
``W A``, ``A^T o`` (A the --axes map): on the raw readings of a simulated FLU recording the header (compiled),
its runtime initialiser and the .m parameters give the calibrated field ``compasscal apply --axes flu`` gives.
Tolerances: ``apply`` writes 9 significant digits (relative 5e-9 of a component, at most |F|); the compiled header
reads float32 and rounds its double result to float32 once (2^-24 = 6e-8 each): 1e-6 of |F| covers both; the
initialiser's values are float32 (the runtime's cc_calibration), rounded once each: 1e-6 too.
"""

from __future__ import annotations

import csv
import re
import shutil
import subprocess

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.data.axes import parse_axes
from compasscal.data.calibration import Calibration
from compasscal.export import export_calibration
from _support.export_helpers import S_UT, make_cal, raw_samples, rel_diff, rotation

GCC = shutil.which("gcc")
FLU = parse_axes("flu")   # body = FLU sensor: y and z negated
MAG = ("mx_counts", "my_counts", "mz_counts")


def _columns(path, names) -> np.ndarray:
    with open(path, newline="") as f:
        return np.array([[float(row[n]) for n in names] for row in csv.DictReader(f)])


@pytest.fixture(scope="module")
def flu_recording(tmp_path_factory):
    """A simulated FRD recording rewritten as an FLU sensor gives it (y, z of mag, accel and gyro negated),
    calibrated with --axes flu, and compasscal apply's output on it."""
    tmp = tmp_path_factory.mktemp("flu")
    assert main(["simulate", "--scenario", "paper", "-o", str(tmp / "sim.csv"), "-q"]) == 0
    with open(tmp / "sim.csv", newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    flip = {header.index(n) for n in ("my_counts", "mz_counts", "ay", "az", "gy", "gz")}
    with open(tmp / "flu.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows([repr(-float(v)) if i in flip else v for i, v in enumerate(row)] for row in rows[1:])
    cal_path = tmp / "flu.json"
    assert main(["calibrate", str(tmp / "flu.csv"), "--axes", "flu", "-o", str(cal_path), "--no-report", "-q"]) == 0
    assert main(["apply", str(cal_path), str(tmp / "flu.csv"), "--axes", "flu", "-o", str(tmp / "applied.csv"),
                 "-q"]) == 0
    cal = Calibration.load(cal_path)
    return tmp, cal, _columns(tmp / "flu.csv", MAG), _columns(tmp / "applied.csv", ("mx", "my", "mz"))


def _c_vector(text: str) -> np.ndarray:
    return np.array([float(v.strip().rstrip("f")) for v in text.split(",")])


def test_matlab_parameters_act_on_the_raw_readings(flu_recording):
    tmp, cal, raw, applied = flu_recording
    export_calibration(cal, "matlab", tmp / "cal.m")
    text = (tmp / "cal.m").read_text()
    a = np.array([[float(v) for v in row.split()] for row in re.search(r"A = \[(.*?)\];", text, re.S)[1].split(";")])
    b = np.array([float(v) for v in re.search(r"b = \[(.*?)\];", text)[1].split()])
    assert rel_diff((raw - b) @ a, applied) <= 1e-8       # magcal's C = (D - b) * A on the chip's readings
    assert rel_diff((raw - cal.offset) @ cal.matrix.T, applied) > 0.05   # what was written before: far off
    assert "--axes flu" in text and "do not map them first" in text


def test_header_and_runtime_initialiser_act_on_the_raw_readings(flu_recording):
    tmp, cal, raw, applied = flu_recording
    export_calibration(cal, "c", tmp / "calibration.h")
    text = (tmp / "calibration.h").read_text()
    assert "--axes flu" in text and "out: body FRD" in text
    init = re.search(r"CALIBRATION_INIT \{\{(.*?)\}, \{\{(.*?)\}, \{(.*?)\}, \{(.*?)\}\}", text)
    offset, rows = _c_vector(init[1]), np.array([_c_vector(init[k]) for k in (2, 3, 4)])
    assert rel_diff((raw - offset) @ rows.T, applied) <= 1e-6
    if GCC is None:
        pytest.skip("gcc not installed: the compiled half did not run (.ci/run installs it)")
    out = _compiled(tmp, "calibration.h", raw)
    assert rel_diff(out, applied) <= 1e-6


def test_interference_term_is_mapped_too(tmp_path):
    """c is in the mapped axes as o is: W (A m - o - c s) = W A (m - A^T o - A^T c s)."""
    axes = parse_axes("enu")
    cal = make_cal(matrix=rotation([0.3, 1, 0.2], 7.0) @ S_UT, frame="accelerometer",
                   interference={"signal": "current", "coefficients": [0.4, -0.2, 0.1], "units": "uT per A"},
                   metadata={"input_axes": {"mag": "enu", "accel": "enu"}})
    mapped = raw_samples(cal, n=200)
    raw = mapped @ axes        # the sensor's readings: body = A sensor
    amps = np.linspace(0.0, 30.0, raw.shape[0])
    if GCC is None:
        pytest.skip("gcc not installed (.ci/run installs it)")
    out = _compiled(tmp_path, "calibration.h", raw, cal=cal, signal=amps)
    assert rel_diff(out, cal.apply(mapped, amps)) <= 1e-6


MAIN = r"""
#include <stdio.h>
#include "%s"

int main(void)
{
    float raw[3], out[3], s;
    while (scanf("%%f %%f %%f %%f", &raw[0], &raw[1], &raw[2], &s) == 4) {
        compasscal_apply(raw, %sout);
        printf("%%.9g %%.9g %%.9g\n", (double)out[0], (double)out[1], (double)out[2]);
    }
    return 0;
}
"""


def _compiled(tmp, header, raw, cal=None, signal=None) -> np.ndarray:
    """The compiled header's output on ``raw`` (float32 inputs, as C reads them), written from ``cal`` if given."""
    if cal is not None:
        export_calibration(cal, "c", tmp / header)
    (tmp / "main.c").write_text(MAIN % (header, "" if signal is None else "s, "))
    exe = tmp / "apply"
    subprocess.run([GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-o", str(exe),
                    str(tmp / "main.c")], check=True, cwd=tmp, capture_output=True)
    s = np.zeros(raw.shape[0]) if signal is None else signal
    text = "\n".join(" ".join(repr(float(np.float32(v))) for v in (*row, si)) for row, si in zip(raw, s))
    res = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True)
    return np.loadtxt(res.stdout.splitlines()).reshape(-1, 3)
