"""The runtime as firmware for a Cortex-M4F (arm-none-eabi-gcc, the host's strict flags, -Os, newlib-nano and libm
linked): what it adds to an image stays within README's budget of 32 KB flash and 8 KB RAM with the 300-sample
buffer (static RAM plus the stack of the deepest path, the fit inside cc_cal_add, libm's frames on it included).
The emulated M4 also runs every test that takes ``runner`` (conftest.py)."""

from __future__ import annotations

from cc_harness import fmt
from cc_m4 import EXCEPTION_FRAME, component_sizes, painted_stack, require_tools, stack_paths
from compasscal.simulation import simulate

FLASH_BUDGET = 32 * 1024
RAM_BUDGET = 8 * 1024


def test_image_within_the_flash_and_ram_budget(tmp_path, host_runner):
    require_tools()
    table = host_runner.exe.parent / "cc_coefficients.c"
    sizes = {name: (flash, ram) for name, flash, ram in component_sizes(tmp_path, table)}
    flash, ram = sizes["everything"]
    paths = stack_paths(tmp_path, table)
    # the stack bound counts libm's and libgcc's frames (read from the linked image's code) on top of the runtime's
    stack = max(p["with_libm"] for p in paths.values())
    assert all(p["with_libm"] >= p["runtime"] for p in paths.values()), paths
    assert flash <= FLASH_BUDGET, sizes
    # a SysTick (or any) interrupt taken on the deepest path stacks its exception frame there too: counted
    assert ram + stack + EXCEPTION_FRAME <= RAM_BUDGET, (sizes, paths)
    # the calibrator's angles never reach libm's large-argument reduction (cc_sincos): 416 bytes it cannot hold
    assert "__kernel_rem_pio2f" not in paths[next(iter(paths))]["path"], paths
    # the measured image holds the real buffer: 300 kept readings of 3 float32 and a uint16 weight each
    assert sizes["calibrator (300 samples)"][1] >= 300 * 14


def test_painted_stack_of_the_fit_within_the_static_bound(tmp_path, host_runner, m4_runner):
    """The fit run inside cc_cal_add on an accelerometer stream (the dip check's path is the deepest), measured by
    painting the emulated M4's stack: at most the static bound with libm, plus one SysTick exception frame (which
    the budget counts, test above), and at least gcc's bound of the runtime's own frames on that path (the stream
    reaches the deepest path: a painter that measured nothing, or a shallower path, fails)."""
    table = host_runner.exe.parent / "cc_coefficients.c"
    path = stack_paths(tmp_path, table)["calibrator (deepest path from cc_cal_add, the fit inside it)"]
    bound = path["with_libm"]
    sim = simulate(1500, motion="sphere", noise_std=0.3, seed=3)
    lines = ["calinit 50 1"] + [f"s {fmt(m)} {fmt(a)}" for m, a in zip(sim.recording.mag, sim.recording.accel_mps2)]
    used = painted_stack(m4_runner, lines)
    assert path["runtime"] <= used <= bound + EXCEPTION_FRAME, (used, path)
