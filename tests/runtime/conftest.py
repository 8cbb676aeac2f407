"""The C runtime's test-vector runner, built once per session for each target: the host (gcc,
cc_harness.build_runner) and an emulated Cortex-M4F (arm-none-eabi-gcc + qemu-system-arm, cc_m4.M4Runner). Every
test that takes ``runner`` runs on both with the same assertions and tolerances (the bounds are float32 rounding
counts and a few ulp of libm, which hold for newlib's float functions as for glibc's). Without the ARM toolchain
the M4 half skips, and fails under ``CI`` (.ci/run installs it)."""

from __future__ import annotations

import pytest

from cc_harness import Runner, build_runner
from cc_m4 import M4Runner, require_tools


@pytest.fixture(scope="session")
def host_runner(tmp_path_factory) -> Runner:
    return Runner(build_runner(tmp_path_factory.mktemp("cc_runtime")))


@pytest.fixture(scope="session")
def m4_runner(tmp_path_factory, host_runner) -> M4Runner:
    require_tools()
    work = tmp_path_factory.mktemp("cc_runtime_m4")
    return M4Runner(work, host_runner.exe.parent / "cc_coefficients.c")


@pytest.fixture(scope="session", params=["host", "m4"])
def runner(request):
    return request.getfixturevalue(f"{request.param}_runner")
