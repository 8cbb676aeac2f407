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
from _support.shared_data import shared_data, skip_or_fail

GCC = shutil.which("gcc")
FLU = parse_axes("flu")   # body = FLU sensor: y and z negated
MAG = ("mx_counts", "my_counts", "mz_counts")


def _columns(path, names) -> np.ndarray:
    with open(path, newline="") as f:
        return np.array([[float(row[n]) for n in names] for row in csv.DictReader(f)])


#: FLU is its own transpose (a bug writing W A^T for W A, or A o for A^T o, passes it); y,z,x (body x = sensor y,
#: a cyclic permutation) is not
MAPPINGS = ("flu", "y,z,x")


@pytest.fixture(scope="module", params=MAPPINGS)
def flu_recording(request, tmp_path_factory):
    """A simulated FRD recording rewritten as a sensor mounted per ``--axes`` gives it (each of mag, accel and gyro
    s = A^T m: body = A sensor), calibrated with that --axes, and compasscal apply's output on it."""
    spec = request.param
    a = parse_axes(spec)
    tmp = tmp_path_factory.mktemp("axes")
    assert main(["simulate", "--scenario", "paper", "-o", str(tmp / "sim.csv"), "-q"]) == 0
    with open(tmp / "sim.csv", newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    groups = [[header.index(n) for n in g] for g in (MAG, ("ax", "ay", "az"), ("gx", "gy", "gz"))]
    for row in rows[1:]:
        for idx in groups:
            sensor = a.T @ np.array([float(row[i]) for i in idx])
            for i, v in zip(idx, sensor):
                row[i] = repr(float(v))
    with open(tmp / "flu.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)
    cal_path = tmp / "flu.json"
    assert main(["calibrate", str(tmp / "flu.csv"), "--axes", spec, "-o", str(cal_path), "--no-report", "-q"]) == 0
    assert main(["apply", str(cal_path), str(tmp / "flu.csv"), "--axes", spec, "-o", str(tmp / "applied.csv"),
                 "-q"]) == 0
    cal = Calibration.load(cal_path)
    return tmp, cal, _columns(tmp / "flu.csv", MAG), _columns(tmp / "applied.csv", ("mx", "my", "mz")), spec


def _c_vector(text: str) -> np.ndarray:
    return np.array([float(v.strip().rstrip("f")) for v in text.split(",")])


def test_matlab_parameters_act_on_the_raw_readings(flu_recording):
    tmp, cal, raw, applied, spec = flu_recording
    export_calibration(cal, "matlab", tmp / "cal.m")
    text = (tmp / "cal.m").read_text()
    a = np.array([[float(v) for v in row.split()] for row in re.search(r"A = \[(.*?)\];", text, re.S)[1].split(";")])
    b = np.array([float(v) for v in re.search(r"b = \[(.*?)\];", text)[1].split()])
    assert rel_diff((raw - b) @ a, applied) <= 1e-8       # magcal's C = (D - b) * A on the chip's readings
    assert rel_diff((raw - cal.offset) @ cal.matrix.T, applied) > 0.05   # what was written before: far off
    assert f"--axes {spec}" in text and "do not map them first" in text


def test_header_and_runtime_initialiser_act_on_the_raw_readings(flu_recording):
    tmp, cal, raw, applied, spec = flu_recording
    export_calibration(cal, "c", tmp / "calibration.h")
    text = (tmp / "calibration.h").read_text()
    assert f"--axes {spec}" in text and "out: body FRD" in text
    init = re.search(r"CALIBRATION_INIT \{\{(.*?)\}, \{\{(.*?)\}, \{(.*?)\}, \{(.*?)\}\}", text)
    offset, rows = _c_vector(init[1]), np.array([_c_vector(init[k]) for k in (2, 3, 4)])
    assert rel_diff((raw - offset) @ rows.T, applied) <= 1e-6
    if GCC is None:
        skip_or_fail("gcc not installed: the compiled half did not run (.ci/run installs it)")
    out = _compiled(tmp, "calibration.h", raw)
    assert rel_diff(out, applied) <= 1e-6


@pytest.mark.parametrize("spec", ["enu", "rbd"])   # ENU is its own transpose, RBD (x = -y, y = x) is not
def test_interference_term_is_mapped_too(tmp_path, spec):
    """c is in the mapped axes as o is: W (A m - o - c s) = W A (m - A^T o - A^T c s)."""
    axes = parse_axes(spec)
    cal = make_cal(matrix=rotation([0.3, 1, 0.2], 7.0) @ S_UT, frame="accelerometer",
                   interference={"signal": "current", "coefficients": [0.4, -0.2, 0.1], "units": "uT per A"},
                   metadata={"input_axes": {"mag": spec, "accel": spec}})
    mapped = raw_samples(cal, n=200)
    raw = mapped @ axes        # the sensor's readings: body = A sensor
    amps = np.linspace(0.0, 30.0, raw.shape[0])
    export_calibration(cal, "c", tmp_path / "calibration.h")
    text = (tmp_path / "calibration.h").read_text()
    w, o = _header_parameters(tmp_path / "calibration.h")
    c = _c_vector(re.search(r"_interference\[3\] = \{(.*?)\}", text)[1])
    # the header's doubles (17 digits): exact to rounding
    assert rel_diff((raw - o - amps[:, None] * c) @ w.T, cal.apply(mapped, amps)) <= 1e-12
    if GCC is None:
        skip_or_fail("gcc not installed (.ci/run installs it)")
    out = _compiled(tmp_path, "calibration.h", raw, cal=cal, signal=amps)
    assert rel_diff(out, cal.apply(mapped, amps)) <= 1e-6


def _header_lines(path) -> list[str]:
    return [line for line in path.read_text().splitlines() if line.startswith((" * raw", " * (body", " * out:"))]


def _header_parameters(path) -> tuple[np.ndarray, np.ndarray]:
    text = path.read_text()
    w = np.array([_c_vector(r) for r in re.findall(r"\{([^{}]*)\}", re.search(r"_matrix\[3\]\[3\] = \{(.*?)\n\};",
                                                                             text, re.S)[1])])
    return w, _c_vector(re.search(r"_offset\[3\] = \{(.*?)\}", text)[1])


def test_a_table_extracted_with_axes_is_folded_as_the_log_with_axes(tmp_path):
    """extract --axes y,z,x writes a table already mapped; calibrate of it records input_axes frd (the table's) and
    the provenance's y,z,x (the log's). The header acts on the log's readings (extract without --axes) as the
    calibration on the mapped table, and says so as the header of calibrate log --axes y,z,x does. Tolerance: both
    tables hold 9 significant digits (5e-9 of a component each), W is a rotation-sized matrix: 1e-8 of |F|."""
    log = shared_data("logs/dronekit_la_log171.bin")
    fit = ["--no-report", "-q", "--max-heading-error", "30", "--model", "sphere"]   # a poor log: a loose limit
    assert main(["extract", str(log), "--axes", "y,z,x", "-o", str(tmp_path / "ext.csv"), "-q"]) == 0
    assert main(["extract", str(log), "-o", str(tmp_path / "raw.csv"), "-q"]) == 0
    assert main(["calibrate", str(tmp_path / "ext.csv"), "-o", str(tmp_path / "ext.json"), *fit]) == 0
    assert main(["calibrate", str(log), "--axes", "y,z,x", "-o", str(tmp_path / "log.json"), *fit]) == 0
    cal = Calibration.load(tmp_path / "ext.json")
    for name in ("ext", "log"):
        export_calibration(Calibration.load(tmp_path / f"{name}.json"), "c", tmp_path / f"{name}.h")
    assert _header_lines(tmp_path / "ext.h") == _header_lines(tmp_path / "log.h")
    assert "--axes y,z,x" in _header_lines(tmp_path / "ext.h")[0]
    w, o = _header_parameters(tmp_path / "ext.h")
    mag = ("mx", "my", "mz")
    raw, mapped = _columns(tmp_path / "raw.csv", mag), _columns(tmp_path / "ext.csv", mag)
    assert rel_diff((raw - o) @ w.T, cal.apply(mapped)) <= 1e-8
    assert rel_diff((raw - cal.offset) @ cal.matrix.T, cal.apply(mapped)) > 0.05   # not folded: far off


def test_a_mapping_not_recorded_is_said_so(tmp_path):
    """compasscal vehicle stores no --axes mapping: the header and the .m take the readings as they are and say the
    mapping is not recorded, not that it is the sensor's own."""
    cal = make_cal(matrix=S_UT, frame="accelerometer")
    assert "input_axes" not in cal.metadata and "provenance" not in cal.metadata
    export_calibration(cal, "c", tmp_path / "c.h")
    export_calibration(cal, "matlab", tmp_path / "c.m")
    for text in ((tmp_path / "c.h").read_text(), (tmp_path / "c.m").read_text()):
        assert "records no --axes mapping" in text and "the sensor's own" not in text
    w, o = _header_parameters(tmp_path / "c.h")
    assert np.array_equal(w, cal.matrix) and np.array_equal(o, cal.offset)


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
