"""The runtime as firmware for a Cortex-M4F (arm-none-eabi-gcc, the host's strict flags, -Os, newlib-nano and libm
linked): what it adds to an image stays within README's budget of 32 KB flash and 8 KB RAM with the 300-sample
buffer (static RAM plus the stack of the deepest path, the fit inside cc_cal_add, libm's frames on it included). The emulated M4 also runs every
test that takes ``runner`` (conftest.py)."""

from __future__ import annotations

from cc_m4 import component_sizes, require_tools, stack_paths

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
    assert ram + stack <= RAM_BUDGET, (sizes, paths)
    # the calibrator's angles never reach libm's large-argument reduction (cc_sincos): 416 bytes it cannot hold
    assert "__kernel_rem_pio2f" not in paths[next(iter(paths))]["path"], paths
    # the measured image holds the real buffer: 300 kept readings of 3 float32 and a uint16 weight each
    assert sizes["calibrator (300 samples)"][1] >= 300 * 14
