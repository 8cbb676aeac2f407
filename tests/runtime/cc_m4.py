"""The runner on an emulated Cortex-M4F: built with arm-none-eabi-gcc for qemu-system-arm's mps2-an386 board
(runtime/test/m4: start-up code and linker script; newlib's rdimon: semihosting stdout and exit), the commands
compiled into the image (``-DCC_EMBEDDED_SCRIPT``), answers read from qemu's stdout.

``M4Runner.run(lines)`` answers exactly as ``cc_harness.Runner.run`` does, so the host tests run unchanged on the
emulated M4 (tests/runtime/test_runtime_m4.py). The library objects are compiled once; each run compiles the
script, links and boots the image. Debian packages: gcc-arm-none-eabi, libnewlib-arm-none-eabi, qemu-system-arm
(.ci/run installs them); missing, a test skips (fails under ``CI``).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

from _support.shared_data import skip_or_fail
from cc_harness import RUNTIME

#: the flags of the host build (-pedantic included) for a Cortex-M4F with its single-precision FPU
ARM_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion", "-mcpu=cortex-m4",
             "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb", "-Os", "-ffunction-sections", "-fdata-sections"]
M4 = RUNTIME / "test" / "m4"
LINK = ["--specs=rdimon.specs", "-T", str(M4 / "mps2.ld"), "-Wl,--gc-sections"]
TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm")
QEMU = ["qemu-system-arm", "-M", "mps2-an386", "-nographic", "-semihosting-config", "enable=on,target=native"]


def have_tools() -> bool:
    return all(shutil.which(tool) for tool in TOOLS)


def require_tools() -> None:
    missing = [tool for tool in TOOLS if shutil.which(tool) is None]
    if missing:
        skip_or_fail(f"{', '.join(missing)} not installed (Debian: apt-get install gcc-arm-none-eabi "
                     "libnewlib-arm-none-eabi qemu-system-arm; .ci/run installs them)")


def arm(cmd: list[str]) -> None:
    """Run an arm-none-eabi step; a warning (-Werror) or error fails with the compiler's message."""
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode:
        raise RuntimeError(f"{cmd[0]} failed:\n{res.stderr[-3000:]}")


def library_sources() -> list[str]:
    return sorted(str(p) for p in (RUNTIME / "src").glob("*.c") if p.name != "cc_coefficients.c")


def script_source(lines: list[str]) -> str:
    """The commands as the C array ``cc_script`` (NULL-terminated) that runner.c reads under CC_EMBEDDED_SCRIPT."""
    return ("const char *const cc_script[] = {\n" + "".join(f"    {json.dumps(line)},\n" for line in lines)
            + "    0\n};\n")


def run_qemu(elf: Path, icount: bool = False, timeout: float = 600.0) -> list[str]:
    """Boot the image; its stdout lines up to the runner's final ``done`` (which must be there: the program ran to
    its end). ``icount``: virtual time advances 1 ns per instruction, so the target's clock counts instructions."""
    cmd = QEMU[:3] + (["-icount", "shift=0"] if icount else []) + QEMU[3:] + ["-kernel", str(elf)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    out = res.stdout.splitlines()
    if res.returncode or not out or out[-1] != "done":
        raise RuntimeError(f"qemu exit {res.returncode}, last lines {out[-3:]}: {res.stderr[-1000:]}")
    return out[:-1]


#: each component's use in a program: declarations, then statements (sizes are the linked image minus an empty one)
COMPONENTS = {
    "apply": ("static cc_calibration c; float r[3] = {1, 2, 3}, o[3];", "cc_apply(&c, r, 0.0f, o); s = o[0];"),
    "heading": ("float b[3] = {20, 0, 40}, a[3] = {0, 0, -9.8f}; cc_heading h;",
                "cc_heading_from_accel(b, a, &h); s = cc_true_heading_deg(h.heading_deg, 3.0f);"),
    "field (WMM2025 + table)": ("cc_geomag_result g;", "cc_geomag_field(&cc_wmm2025, 47, 8, 0, 2026, 0, &g);"
                                                       " s = g.declination_deg;"),
    "calibrator (300 samples)": ("static cc_calibrator cal; cc_cal_config cfg; float m[3] = {1, 2, 3};",
                                 "cc_cal_default_config(&cfg, 50, 1); cc_cal_init(&cal, &cfg);"
                                 " cc_cal_add(&cal, m, 0); cc_cal_finish(&cal); s = cal.offset[0];"),
    "live lines": ("char buf[96]; float lm[3] = {1, 2, 3};", "s = (float)cc_format_sample(buf, 96, lm, lm, 3);"),
}


def image_size(elf: Path) -> tuple[int, int]:
    """Flash (text + data) and static RAM (data + bss) of a linked image, bytes."""
    out = subprocess.run(["arm-none-eabi-size", str(elf)], capture_output=True, text=True, check=True).stdout
    text, data, bss = (int(v) for v in out.splitlines()[1].split()[:3])
    return text + data, data + bss


def build_image(work: Path, table: Path, name: str, decl: str, body: str) -> Path:
    """A firmware image (newlib-nano, libm) whose main declares ``decl`` and runs ``body``."""
    main = work / f"size_{name}.c"
    main.write_text('#include "compasscal_rt.h"\nvolatile float s;\nint main(void)\n{\n    ' + decl +
                    "\n    " + body + "\n    return 0;\n}\n")
    elf = main.with_suffix(".elf")
    arm(["arm-none-eabi-gcc", *ARM_FLAGS, f"-I{RUNTIME / 'src'}", str(M4 / "startup.c"), str(main),
         *library_sources(), str(table), "--specs=nano.specs", *LINK, "-lm", "-o", str(elf)])
    return elf


def component_sizes(work: Path, table: Path) -> list[tuple[str, int, int]]:
    """What each component, and all of them together ("everything"), adds to a firmware image: linked with
    newlib-nano and libm, minus an empty program with the same start-up code."""
    def build(name: str, decl: str, body: str) -> tuple[int, int]:
        return image_size(build_image(work, table, name, decl, body))

    base = build("empty", "", "s = 0.0f;")
    rows = []
    for i, (name, (decl, body)) in enumerate(COMPONENTS.items()):
        flash, ram = build(f"c{i}", decl, body)
        rows.append((name, flash - base[0], ram - base[1]))
    flash, ram = build("all", " ".join(d for d, _ in COMPONENTS.values()), " ".join(b for _, b in COMPONENTS.values()))
    rows.append(("everything", flash - base[0], ram - base[1]))
    return rows


def call_graph(work: Path) -> tuple[dict[str, int], dict[str, set[str]]]:
    """gcc's own call graph of the runtime's sources for the M4 (-fcallgraph-info=su): every function's static stack
    frame (bytes) and the functions it calls. Static functions are named as extern ones (their names are unique
    across the sources; checked)."""
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    for src in sorted((RUNTIME / "src").glob("cc_*.c")):
        if src.name == "cc_coefficients.c":
            continue
        obj = work / f"{src.stem}.o"
        arm(["arm-none-eabi-gcc", *ARM_FLAGS, "-fcallgraph-info=su", f"-I{RUNTIME / 'src'}", "-c", str(src),
             "-o", str(obj)])
        for line in obj.with_suffix(".ci").read_text().splitlines():
            if line.startswith("node:") and " bytes (static)" in line:
                title = line.split('title: "', 1)[1].split('"', 1)[0]
                name = title.rsplit(":", 1)[-1]
                assert name not in frames, f"{name} defined twice: the stack bound would merge them"
                frames[name] = int(line.split(" bytes (static)")[0].rsplit("\\n", 1)[-1])
            elif line.startswith("edge:"):
                source = line.split('sourcename: "', 1)[1].split('"', 1)[0].rsplit(":", 1)[-1]
                target = line.split('targetname: "', 1)[1].split('"', 1)[0].rsplit(":", 1)[-1]
                calls.setdefault(source, set()).add(target)
    return frames, calls


def deepest(frames: dict[str, int], calls: dict[str, set[str]], root: str, seen: tuple[str, ...] = ()) -> int:
    """The largest sum of the runtime's frames along any call path from ``root`` (libm's and newlib's frames are
    not in gcc's graph: ``stack_paths`` adds them from the linked image); the runtime has no recursion (a cycle
    fails)."""
    assert root not in seen, f"recursion through {root}"
    return frames.get(root, 0) + max((deepest(frames, calls, c, seen + (root,)) for c in calls.get(root, ())
                                      if c in frames), default=0)


#: a Thumb-2 prologue's stack: ``push``/``stmdb sp!`` (4 bytes a core register), ``vpush`` (8 a d register, 4 an s
#: register), ``sub sp`` by an immediate; a call is ``bl``, or ``b``/``b.w`` to the start of another function (a tail
#: call, counted as a call on top of the caller's frame: an upper bound, as the caller may have popped its own)
_INSN = re.compile(r"^\s*[0-9a-f]+:\s+(\S+)\s*(.*)$")
_FUNC = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
_TARGET = re.compile(r"^([0-9a-f]+) <([^>+]+)>")


def _register_bytes(operands: str) -> int:
    """Bytes a push / vpush register list takes: {r4, r5, lr} 12, {d8-d9} 16, {s16-s17} 8."""
    total = 0
    for item in operands.strip("{} ").split(","):
        item = item.strip()
        if not item:
            continue
        first, _, last = item.partition("-")
        size = 8 if first.startswith("d") else 4
        if last:
            total += size * (int(last.lstrip("dsr")) - int(first.lstrip("dsr")) + 1)
        else:
            total += size
    return total


def binary_frames(elf: Path) -> tuple[dict[str, int], dict[str, set[str]], set[str]]:
    """Every function's stack frame (bytes) and callees in a linked image, read from its machine code
    (arm-none-eabi-objdump): the runtime's functions and what the image links from newlib's libm and libgcc, whose
    objects come without gcc's stack figures. Also the functions whose stack cannot be bounded from the code
    (an indirect call ``blx rN``, or sp moved by a register)."""
    text = subprocess.run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(elf)], capture_output=True,
                          text=True, check=True).stdout
    starts: dict[str, str] = {}
    body: dict[str, list[tuple[str, str]]] = {}
    name = None
    for line in text.splitlines():
        head = _FUNC.match(line)
        if head:
            name = head.group(2)
            starts[head.group(1).lstrip("0") or "0"] = name
            body[name] = []
            continue
        insn = _INSN.match(line)
        if insn and name is not None:
            body[name].append((insn.group(1), insn.group(2)))
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    unbounded: set[str] = set()
    for name, insns in body.items():
        size = 0
        for op, args in insns:
            args = args.split("@")[0].strip()
            if op in ("push", "push.w", "vpush", "vpush.w"):
                size += _register_bytes(args)
            elif op in ("stmdb", "stmdb.w") and args.startswith("sp!"):
                size += _register_bytes(args.split(",", 1)[1])
            elif op in ("sub", "sub.w", "subw") and args.startswith("sp,"):
                imm = args.rsplit("#", 1)
                if len(imm) == 2:
                    size += int(imm[1], 0)
                else:
                    unbounded.add(name)
            elif op in ("blx",) and not _TARGET.match(args):
                unbounded.add(name)
            elif op in ("bl", "blx", "b", "b.w", "b.n"):
                target = _TARGET.match(args)
                if target is None:
                    continue
                callee = starts.get(target.group(1).lstrip("0") or "0")
                if callee is not None and callee != name:
                    calls.setdefault(name, set()).add(callee)
        frames[name] = size
    return frames, calls, unbounded


def reachable(calls: dict[str, set[str]], root: str) -> set[str]:
    seen, todo = set(), [root]
    while todo:
        f = todo.pop()
        if f not in seen:
            seen.add(f)
            todo.extend(calls.get(f, ()))
    return seen


#: the entry points whose deepest call path the stack bound is (the fit runs inside cc_cal_add)
STACK_ROOTS = {"calibrator (deepest path from cc_cal_add, the fit inside it)": "cc_cal_add",
               "field (cc_geomag_field)": "cc_geomag_field",
               "heading (cc_heading_from_accel -> cc_heading_from_pitch_roll)": "cc_heading_from_accel"}


def _deepest_path(frames: dict[str, int], calls: dict[str, set[str]], root: str, seen: tuple[str, ...] = ()
                  ) -> tuple[int, list[str]]:
    assert root not in seen, f"recursion through {root}"
    best, path = 0, []
    for callee in calls.get(root, ()):
        if callee in frames:
            size, below = _deepest_path(frames, calls, callee, seen + (root,))
            if size > best:
                best, path = size, below
    return frames.get(root, 0) + best, [root, *path]


def stack_paths(work: Path, table: Path) -> dict[str, dict]:
    """The stack of each entry point's deepest call path, two ways: gcc's call graph of the runtime's sources
    (``call_graph``: the runtime's frames only, libm's not in it) and the machine code of the linked image
    (``binary_frames``: newlib's libm and libgcc too, whose objects carry no stack figures). Per entry point:
    ``runtime`` (bytes, gcc), ``with_libm`` (bytes, the image), ``path`` (the deepest path in the image) and
    ``libm`` (the library functions on it with their frames). The runtime's own frames read from the image are
    checked against gcc's (a parser that misread a prologue fails here, not silently)."""
    frames, calls = call_graph(work)
    elf = build_image(work, table, "stack", " ".join(d for d, _ in COMPONENTS.values()),
                      " ".join(b for _, b in COMPONENTS.values()))
    image_frames, image_calls, unbounded = binary_frames(elf)
    out = {}
    for label, root in STACK_ROOTS.items():
        on_path = reachable(image_calls, root)
        assert not on_path & unbounded, f"stack not bounded in {sorted(on_path & unbounded)}"
        for name in on_path:
            own = frames.get(name, frames.get(name.split(".")[0]))
            assert own is None or own == image_frames[name], (name, own, image_frames[name])
        size, path = _deepest_path(image_frames, image_calls, root)
        out[label] = {"runtime": deepest(frames, calls, root), "with_libm": size, "path": path,
                      "libm": [(f, image_frames[f]) for f in path if not f.startswith("cc_")]}
    return out


#: what a SysTick interrupt may add to a measured stack: the exception frame with the FPU's state (26 words) and
#: the handler's own frame (cc_systick, a leaf: 0-8 bytes)
EXCEPTION_FRAME = 26 * 4 + 8


def painted_stack(runner: "M4Runner", lines: list[str]) -> int:
    """The stack the emulated M4 used (bytes below run_line's stack pointer) while running ``lines``: painted before
    them, read after (runner.c "paint" / "stackused"). The runner's own sscanf / printf between the commands count
    too (about 900-1,100 bytes), so the figure measures the runtime where it is above that."""
    out = runner.run(["paint", *lines, "stackused"])
    return int(out[-1].split()[1])


class M4Runner:
    """The test-vector runner on the emulated Cortex-M4F, with ``Runner``'s interface."""

    def __init__(self, work: Path, table: Path, icount: bool = False):
        self.work, self.icount, self.runs = work, icount, 0
        self.objects = []
        for src in [*library_sources(), str(table), str(M4 / "startup.c"), str(RUNTIME / "test" / "runner.c")]:
            obj = work / (Path(src).stem + ".m4.o")
            arm(["arm-none-eabi-gcc", *ARM_FLAGS, "-DCC_EMBEDDED_SCRIPT", "-DCC_RUNNER_IGRF",
                 f"-I{RUNTIME / 'src'}", "-c", src, "-o", str(obj)])
            self.objects.append(str(obj))

    def build(self, lines: list[str]) -> Path:
        self.runs += 1
        script = self.work / f"script{self.runs}.c"
        script.write_text(script_source(lines))
        elf = script.with_suffix(".elf")
        arm(["arm-none-eabi-gcc", *ARM_FLAGS, str(script), *self.objects, *LINK, "-lm", "-o", str(elf)])
        return elf

    def run(self, lines: list[str]) -> list[str]:
        return run_qemu(self.build(lines), icount=self.icount)
