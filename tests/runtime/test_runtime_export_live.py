"""`compasscal export --format c` fills the runtime's cc_calibration directly, and the runtime's streaming lines are
read by `compasscal live`'s own line parser.

The exported initialiser holds the double values as float literals: each constant is rounded to float32 once
(relative error u = 2^-24), exactly as the C struct stores them, so the exported struct gives bit-for-bit the same
result as the struct filled from the same float32 values (checked), and Calibration.apply within the bound of
test_runtime_apply."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np

from cc_harness import CFLAGS, RUNTIME, U32, f32, floats, fmt
from compasscal.data.calibration import Calibration
from compasscal.cli.main import main
from compasscal.live.lines import LineParser

PROGRAM = r"""
#include <stdio.h>
#include "compasscal_rt.h"
#include "calibration.h"

int main(void)
{
    cc_calibration cal = MAG_CALIBRATION_INIT;
    float raw[3], out[3], signal;
    while (scanf("%f %f %f %f", &raw[0], &raw[1], &raw[2], &signal) == 4) {
        cc_apply(&cal, raw, signal, out);
        printf("%.9g %.9g %.9g %d %.9g\n", (double)out[0], (double)out[1], (double)out[2], cal.interference_signal,
               (double)cal.predicted_heading_error_level_deg);
    }
    return 0;
}
"""


def test_exported_header_fills_the_runtime_struct(tmp_path, runner):
    rng = np.random.default_rng(2)
    cal = Calibration(offset=[12.5, -30.25, 4.0], matrix=np.eye(3) + rng.uniform(-0.05, 0.05, (3, 3)),
                      field_strength=49.5, units="uT", model="full-accel", frame="accelerometer",
                      quality={"predicted_heading_error_deg": {"level": 0.31, "tilt30": 0.52}},
                      interference={"signal": "current", "coefficients": [0.5, -0.2, 1.1], "units": "uT/A"})
    cal.save(tmp_path / "cal.json")
    assert main(["export", str(tmp_path / "cal.json"), "--format", "c", "--prefix", "mag",
                 "-o", str(tmp_path / "calibration.h")]) == 0
    (tmp_path / "main.c").write_text(PROGRAM)
    exe = tmp_path / "apply"
    subprocess.run([shutil.which("gcc"), *CFLAGS, f"-I{RUNTIME / 'src'}", f"-I{tmp_path}", str(tmp_path / "main.c"),
                    str(RUNTIME / "src" / "cc_apply.c"), "-lm", "-o", str(exe)], check=True, capture_output=True)
    raw = f32(rng.uniform(-100, 100, (200, 3)))
    signal = f32(rng.uniform(0, 20, 200))
    text = "\n".join(f"{fmt(r)} {fmt([s])}" for r, s in zip(raw, signal))
    out = floats(subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout.splitlines())
    assert np.all(out[:, 3] == 1) and np.allclose(out[:, 4], 0.31, atol=1e-6)
    expected = cal.apply(raw, signal)
    bound = 8 * U32 * (np.abs(raw) + np.abs(cal.offset) + np.abs(signal[:, None] * [0.5, 0.2, 1.1])) @ \
        np.abs(cal.matrix).T
    assert np.all(np.abs(out[:, :3] - expected) <= bound)
    # the runner's struct, filled from the same float32 values, gives the identical bits
    c = [0.5, -0.2, 1.1]
    lines = [f"cal {fmt(cal.offset)} {fmt(cal.matrix)} {fmt(c)} 1 {fmt([49.5])} 0.31 0.52"]
    lines += [f"apply {fmt(r)} {fmt([s])}" for r, s in zip(raw, signal)]
    assert np.array_equal(floats(runner.run(lines)), out[:, :3])


def test_live_parser_reads_the_runtime_lines(runner):
    """Samples as key=value lines, status as '#' lines: LineParser takes every sample and counts nothing as
    malformed. cc_format_float prints `digits` decimals without printf: values within half a unit of the last."""
    rng = np.random.default_rng(3)
    mag = f32(rng.uniform(-60, 60, (50, 3)))
    accel = f32(rng.normal(0, 3, (50, 3)) + [0, 0, -9.8])
    lines = ["calinit 50 1"]
    for m, a in zip(mag, accel):
        lines += [f"line 3 {fmt(m)} {fmt(a)}", f"s {fmt(m)} {fmt(a)}"]
    lines += ["status", "line 2 -0.004 1e9 nan 0 0 0", "line 3 123456789 -3e38 inf 0 0 0"]
    out = runner.run(lines)
    parser = LineParser(units="uT", accel_units="mps2")
    samples = parser.parse(out[:-2])
    assert parser.malformed == 0 and len(samples) == 50
    assert out[-3].startswith("# compasscal-rt state=collecting")
    assert np.all(np.abs(samples.mag - mag) <= 0.0005 + 4 * U32 * np.abs(mag))
    assert np.all(np.abs(samples.accel_mps2 - accel) <= 0.0005 + 4 * U32 * np.abs(accel))
    # beyond the integer path a mantissa and exponent, still a number the parser reads; inf and nan by name
    assert out[-2] == "mx=-0.00 my=1.00e09 mz=nan ax=0.00 ay=0.00 az=0.00"
    big = parser.parse(out[-2:])
    assert parser.malformed == 0 and big.mag[0, 1] == 1e9
    assert np.allclose(big.mag[1, :2], [1.235e8, -3.0e38], rtol=1e-3) and np.isinf(big.mag[1, 2])
