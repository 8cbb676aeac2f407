"""C header export: compiled with gcc -std=c99 -Wall -Werror and run on the same vectors as compasscal."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from compasscal.export import export_calibration
from _support.export_helpers import S_UT, make_cal, raw_samples, rel_diff, rotation
from _support.shared_data import skip_or_fail

GCC = shutil.which("gcc")


@pytest.fixture(autouse=True)
def _need_gcc():
    # .ci/run installs gcc; elsewhere the C tests say why they did not run
    if GCC is None:
        skip_or_fail("gcc not installed (.ci/run installs it)")

MAIN = r"""
#include <stdio.h>
#include "calibration.h"

int main(void)
{
    float raw[3], out[3];
    while (scanf("%f %f %f", &raw[0], &raw[1], &raw[2]) == 3) {
        compasscal_apply(raw, out);
        printf("%.9g %.9g %.9g\n", (double)out[0], (double)out[1], (double)out[2]);
    }
    return 0;
}
"""


def run_header(tmp_path, cal, raw, **kw):
    export_calibration(cal, "c", tmp_path / "calibration.h", **kw)
    (tmp_path / "main.c").write_text(MAIN)
    exe = tmp_path / "apply"
    subprocess.run([GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-o", str(exe),
                    str(tmp_path / "main.c")], check=True, cwd=tmp_path, capture_output=True)
    # the C side reads float32 inputs: feed exactly what it will see, so only the output rounding differs
    raw32 = raw.astype(np.float32).astype(np.float64)
    text = "\n".join(" ".join(repr(float(np.float32(v))) for v in row) for row in raw32)
    res = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True)
    return raw32, np.loadtxt(res.stdout.splitlines()).reshape(-1, 3)


@pytest.mark.parametrize("matrix,frame", [(S_UT, "sensor"), (rotation([0.2, 1, 0.3], 5.0) @ S_UT, "accelerometer")])
def test_compiled_header_matches_apply(tmp_path, matrix, frame):
    cal = make_cal(matrix=matrix, frame=frame)
    raw = raw_samples(cal, n=300)
    raw32, out = run_header(tmp_path, cal, raw)
    assert out.shape == raw.shape
    assert rel_diff(out, cal.apply(raw32)) <= 1e-6  # full W, rotation included: no symmetric-part loss


def test_counts_with_scale_outputs_gauss(tmp_path):
    cal = make_cal(units="counts", offset=(130.0, -327.0, 54.5), strength=545.0)
    raw = raw_samples(cal, n=100)
    raw32, out = run_header(tmp_path, cal, raw, counts_per_gauss=1090.0)
    assert rel_diff(out, cal.apply(raw32) / 1090.0) <= 1e-6
    assert "input counts, output gauss" in (tmp_path / "calibration.h").read_text()


TWO = r"""
#include <stdio.h>
#include "mag1.h"
#include "mag2.h"

int main(void)
{
    float raw[3] = {1.0f, 2.0f, 3.0f}, a[3], b[3];
    mag1_apply(raw, a);
    mag2_apply(raw, b);
    printf("%.9g %.9g %.9g\n%.9g %.9g %.9g\n", (double)a[0], (double)a[1], (double)a[2],
           (double)b[0], (double)b[1], (double)b[2]);
    return 0;
}
"""


def test_two_prefixes_in_one_translation_unit(tmp_path):
    from compasscal.cli.main import main

    cals = [make_cal(), make_cal(matrix=S_UT * 1.1, offset=(-4.0, 7.0, 1.0))]
    for i, cal in enumerate(cals, 1):
        cal.save(tmp_path / f"cal{i}.json")
        assert main(["export", str(tmp_path / f"cal{i}.json"), "--format", "c", "--prefix", f"mag{i}",
                     "-o", str(tmp_path / f"mag{i}.h")]) == 0
        assert f"#ifndef MAG{i}_CALIBRATION_H" in (tmp_path / f"mag{i}.h").read_text()
    (tmp_path / "two.c").write_text(TWO)
    exe = tmp_path / "two"
    subprocess.run([GCC, "-std=c99", "-Wall", "-Werror", "-o", str(exe), str(tmp_path / "two.c")], check=True,
                   cwd=tmp_path, capture_output=True)
    out = np.loadtxt(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines())
    raw = np.array([[1.0, 2.0, 3.0]])
    for row, cal in zip(out, cals):
        np.testing.assert_allclose(row, cal.apply(raw)[0], rtol=1e-6)


WITH_SIGNAL = r"""
#include <stdio.h>
#include "calibration.h"

int main(void)
{
    float raw[3], signal, out[3];
    while (scanf("%f %f %f %f", &raw[0], &raw[1], &raw[2], &signal) == 4) {
        compasscal_apply(raw, signal, out);
        printf("%.9g %.9g %.9g\n", (double)out[0], (double)out[1], (double)out[2]);
    }
    return 0;
}
"""


def _compile(tmp_path, source, name):
    (tmp_path / f"{name}.c").write_text(source)
    exe = tmp_path / name
    res = subprocess.run([GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-o", str(exe),
                          str(tmp_path / f"{name}.c"), "-lm"], cwd=tmp_path, capture_output=True, text=True)
    return exe, res


def run_with_signal(tmp_path, cal, raw, signal):
    with pytest.warns(UserWarning, match="interference term: compasscal_apply"):
        notes = export_calibration(cal, "c", tmp_path / "calibration.h")
    exe, res = _compile(tmp_path, WITH_SIGNAL, "apply_signal")
    assert res.returncode == 0, res.stderr
    raw32 = raw.astype(np.float32).astype(np.float64)
    sig32 = np.asarray(signal).astype(np.float32).astype(np.float64)
    text = "\n".join(" ".join(repr(float(np.float32(v))) for v in [*row, s]) for row, s in zip(raw32, sig32))
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout
    return raw32, sig32, np.array([[float(v) for v in line.split()] for line in out.splitlines()]), notes


@pytest.mark.parametrize("signal_name,scale", [("current", 30.0), ("throttle", 1.0)])
def test_header_apply_takes_the_interference_signal(tmp_path, signal_name, scale):
    """W (raw - o - c s) as Calibration.apply, on random readings and signals; the C side sees exactly the float32
    inputs, so only its one rounding of the output to float32 differs: at most half an ulp, 2^-24 of |out|, taken
    at 2^-23."""
    rng = np.random.default_rng(7)
    coefficients = [0.5, -0.2, 0.1] if signal_name == "current" else [15.0, -6.0, 3.0]
    cal = make_cal(matrix=rotation([0.2, 1, 0.3], 5.0) @ S_UT, frame="accelerometer",
                   interference={"signal": signal_name, "coefficients": coefficients})
    raw = raw_samples(cal, n=400, seed=3) + rng.normal(scale=5.0, size=(400, 3))
    signal = rng.uniform(0.0, scale, size=400)
    raw32, sig32, out, notes = run_with_signal(tmp_path, cal, raw, signal)
    expected = cal.apply(raw32, sig32)
    assert rel_diff(out, expected) <= 2.0 ** -23
    # the term matters at this size: leaving it out would be far outside that tolerance
    assert rel_diff(cal.apply(raw32, 0.0 * sig32), expected) > 1e-3
    assert any("compasscal_apply(raw, signal, out) takes the" in n for n in notes)
    text = (tmp_path / "calibration.h").read_text()
    assert f"#define COMPASSCAL_INTERFERENCE_SIGNAL {1 if signal_name == 'current' else 2}" in text


def test_referee_example_at_20_amps(tmp_path):
    """The referee's case: c = (0.5, -0.2, 0.1) uT/A at 20 A, where W (raw - o) alone is ~11 uT off."""
    cal = make_cal(interference={"signal": "current", "coefficients": [0.5, -0.2, 0.1]})
    raw = raw_samples(cal, n=5, seed=1)
    raw32, sig32, out, _ = run_with_signal(tmp_path, cal, raw, np.full(5, 20.0))
    assert rel_diff(out, cal.apply(raw32, sig32)) <= 2.0 ** -23
    assert np.min(np.linalg.norm(cal.apply(raw32, sig32) - cal.apply(raw32, 0.0 * sig32), axis=1)) > 5.0


def test_header_with_a_term_refuses_a_call_without_the_signal(tmp_path):
    """Code written for a header without the term fails to compile against one with it: never silently
    uncompensated."""
    cal = make_cal(interference={"signal": "current", "coefficients": [0.5, -0.2, 0.1]})
    with pytest.warns(UserWarning, match="interference term"):
        export_calibration(cal, "c", tmp_path / "calibration.h")
    _, res = _compile(tmp_path, MAIN, "old_call")
    assert res.returncode != 0 and "compasscal_apply" in res.stderr


def test_non_finite_reading_is_nan_on_every_axis(tmp_path):
    """A reading or a signal that is not finite is a NaN row, as Calibration.apply gives it (W has zeros, so
    inf * 0 alone would leave some axes inf and others NaN)."""
    cal = make_cal(interference={"signal": "current", "coefficients": [0.5, -0.2, 0.1]})
    raw = np.array([[np.inf, 1.0, 2.0], [1.0, np.nan, 2.0], [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    signal = np.array([1.0, 1.0, np.inf, 2.0])
    _, _, out, _ = run_with_signal(tmp_path, cal, raw, signal)
    expected = cal.apply(raw, signal)
    assert np.isnan(expected[:3]).all() and np.isnan(out[:3]).all()
    assert rel_diff(out[3:], expected[3:]) <= 2.0 ** -23
