"""The Arduino example sketch compiles as C++ (g++ -Wall -Wextra -Werror, as the Arduino cores compile sketches)
against a minimal stand-in for Arduino.h, with a header written by `compasscal export --format c`, and prints a
heading line that compasscal computes the same way (true heading = calibrated magnetic + WMM declination)."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from cc_harness import CFLAGS, RUNTIME, build_runner
from _support.shared_data import skip_or_fail
from compasscal.data.calibration import Calibration
from compasscal.export.c_header import header_text
from compasscal.geomag import field
from compasscal.geometry.heading import heading_from_accel, true_heading

ARDUINO_H = r"""
#include <cstdio>
#include <cstdlib>
struct StandInSerial {
    void begin(long) {}
    void print(const char *s) { std::printf("%s", s); }
    void print(float v, int digits) { std::printf("%.*f", digits, (double)v); }
    void println(const char *s) { std::printf("%s\n", s); }
    void println(int v) { std::printf("%d\n", v); }
};
static StandInSerial Serial;
inline void delay(int) { std::fflush(stdout); std::exit(0); }
"""


def test_example_sketch_compiles_and_prints_the_true_heading(tmp_path):
    gxx, gcc = shutil.which("g++"), shutil.which("gcc")
    if gxx is None or gcc is None:
        skip_or_fail("g++ not installed (.ci/run installs it)")
    build_runner(tmp_path)  # generates tmp_path/cc_coefficients.c as the build does
    cal = Calibration(offset=[1.0, 2.0, 3.0], matrix=np.eye(3), field_strength=48.0, units="uT", model="full",
                      quality={"predicted_heading_error_deg": {"level": 0.3, "tilt30": 0.6}})
    (tmp_path / "calibration.h").write_text(header_text(cal, prefix="mag"))
    (tmp_path / "Arduino.h").write_text(ARDUINO_H)
    sketch = tmp_path / "sketch.cpp"
    sketch.write_text((RUNTIME / "examples" / "heading" / "heading.ino").read_text()
                      + "\nint main() { setup(); for (;;) { loop(); } }\n")
    objects = []
    for src in [*sorted((RUNTIME / "src").glob("cc_*.c")), tmp_path / "cc_coefficients.c"]:
        if src.parent == RUNTIME / "src" and src.name == "cc_coefficients.c":
            continue
        obj = tmp_path / f"{src.stem}.o"
        subprocess.run([gcc, *CFLAGS, f"-I{RUNTIME / 'src'}", "-c", str(src), "-o", str(obj)], check=True,
                       capture_output=True)
        objects.append(str(obj))
    exe = tmp_path / "sketch"
    res = subprocess.run([gxx, "-Wall", "-Wextra", "-Werror", "-include", "Arduino.h", f"-I{tmp_path}",
                          f"-I{RUNTIME / 'src'}", str(sketch), *objects, "-lm", "-o", str(exe)],
                         capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    line = subprocess.run([str(exe)], capture_output=True, text=True, check=True, timeout=10).stdout.strip()
    values = dict(item.split("=") for item in line.split())
    # the sketch's placeholder readings: a level board, mag (15, -15, 40) uT, Zurich on 2026-06-01
    body = cal.apply(np.array([15.0, -15.0, 40.0]))
    site = field(47.37, 8.54, 0.4, 2026 + 151 / 365)
    expected = float(true_heading(heading_from_accel(body, np.array([0.0, 0.0, -9.81])).heading_deg,
                                  site.declination_deg))
    assert abs(float(values["heading_true_deg"]) - expected) <= 0.01
    assert abs(float(values["uncertainty_deg"]) - float(np.hypot(0.3, site.declination_uncertainty_deg))) <= 0.01
    assert values["flags"] == "0"
