"""The documentation site: ``mkdocs build --strict`` passes (any warning fails: a broken link, a page left out of
the navigation, a docstring mkdocstrings cannot render), and every tutorial's commands work as written.

The commands are the ```` ```sh ```` blocks of each page, run in order in a fresh directory, one line each (a
plain ``compasscal ...`` line through ``compasscal.cli.main.main`` in this process, a line with a pipe,
redirection or ``&`` in a shell):
``# exit N`` at the end of a line is the exit code it must give (default 0), a trailing ``&`` starts it in the
background (stopped with Ctrl-C, SIGINT, when the page is done), ```` ```python title="NAME" ```` blocks are written
to ``NAME`` and untitled ```` ```python ```` blocks are run. ``../shared/data`` is the shared data beside the
repository; the live page's port is replaced by a free one.

What a command prints is shown in a ```` ```text title="output" ```` block after it: the output of the last command
(or untitled python block) run before it. Every line of that block must be a line of what it printed (standard
output and standard error, in any order): the words as written, every number equal to the printed one to the
precision the page prints it (the page's ``2.5`` holds for a printed ``2.54``, not for ``2.6``; ``5.00`` not for
``5.02``), and ``...`` standing for text the page leaves out (a time, the rest of a long line). Only deterministic
commands get an output block: simulated data with their seeds, or a file in ``../shared/data``.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _support.shared_data import skip_or_fail

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SHARED = (ROOT / ".." / "shared" / "data").resolve()
DOCS_PACKAGES = ("mkdocs", "mkdocstrings", "mkdocstrings_handlers.python", "material")
BLOCK = re.compile(r"^```(\w+)([^\n]*)\n(.*?)^```", re.M | re.S)
EXIT = re.compile(r"\s+#\s*exit\s+(\d+)\s*$")
#: a number as the commands print them, and the page's "..." (text left out)
NUMBER_OR_GAP = re.compile(r"\.\.\.|[-+]?\d+(?:\.\d+)?")
PAGES = sorted(p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md"))
#: the port the live tutorial names
LIVE_PORT = "8765"


def _require_mkdocs() -> None:
    missing = [m for m in DOCS_PACKAGES if importlib.util.find_spec(m.split(".")[0]) is None
               or importlib.util.find_spec(m) is None]
    if missing:
        msg = f"{', '.join(missing)} not installed (pip install -e '.[docs]')"
        skip_or_fail(msg + ": the docs build is part of CI")


def test_docs_build_strict(tmp_path):
    _require_mkdocs()
    site = tmp_path / "site"
    start = time.monotonic()
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
                          str(ROOT / "mkdocs.yml"), "--site-dir", str(site)], cwd=ROOT, capture_output=True,
                         text=True, timeout=300, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    elapsed = time.monotonic() - start
    assert res.returncode == 0, res.stderr[-4000:]
    assert not re.search(r"^(WARNING|ERROR)", res.stderr, re.M), res.stderr[-4000:]
    # every page was built, and the API reference holds the docstrings, not just a heading
    for page in PAGES:
        built = site / (page[:-3] + "/index.html" if page != "index.md" else "index.html")
        assert built.exists(), page
    pipeline = (site / "reference" / "pipeline" / "index.html").read_text(encoding="utf-8")
    assert "run_calibration" in pipeline and "raise FitRefused" in pipeline
    assert "compute_heading" in (site / "reference" / "heading" / "table" / "index.html").read_text(encoding="utf-8")
    print(f"mkdocs build --strict: {elapsed:.1f} s")


# ------------------------------------------------------------------------------------------------ tutorials
def _free_port() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return str(s.getsockname()[1])


def _steps(text: str) -> list[tuple[str, str, str]]:
    """(kind, name, body) in page order: ("run", "", command line), ("file", name, text), ("python", "", code),
    ("output", "", what the step before printed)."""
    steps = []
    for lang, info, body in BLOCK.findall(text):
        title = re.search(r'title="([^"]+)"', info)
        if lang == "sh":
            steps += [("run", "", ln.strip()) for ln in body.splitlines() if ln.strip()]
        elif lang == "python":
            steps.append(("file", title.group(1), body) if title else ("python", "", body))
        elif lang == "text" and title is not None and title.group(1) == "output":
            steps.append(("output", "", body))
    return steps


def _line_matcher(line: str) -> tuple[re.Pattern, list[tuple[float, float]]]:
    """A page's output line as a pattern of a printed line (words as written, any run of spaces for a run of spaces,
    a number for each number, anything for "..."), and each number with half a unit of its last printed digit."""
    pattern, numbers, at = [], [], 0
    for token in NUMBER_OR_GAP.finditer(line):
        pattern.append(re.sub(r"(\\\s)+", r"\\s+", re.escape(line[at:token.start()])))
        if token.group() == "...":
            pattern.append(".*?")
        else:
            decimals = len(token.group().partition(".")[2])
            pattern.append(r"([-+]?\d+(?:\.\d+)?)")
            numbers.append((float(token.group()), 0.5 * 10.0 ** -decimals))
        at = token.end()
    pattern.append(re.sub(r"(\\\s)+", r"\\s+", re.escape(line[at:])))
    return re.compile("".join(pattern)), numbers


def _prints_line(line: str, printed: list[str]) -> bool:
    pattern, numbers = _line_matcher(line)
    for out in printed:
        m = pattern.fullmatch(out)
        if m and all(abs(float(got) - want) <= tol * (1 + 1e-9) for got, (want, tol) in zip(m.groups(), numbers)):
            return True
    return False


def _check_output(page: str, step: str, shown: str, printed: str) -> None:
    """Every line the page shows for ``step`` is a line it printed (see the module's docstring)."""
    lines = [ln.strip() for ln in printed.splitlines()]
    missing = [ln.strip() for ln in shown.splitlines() if ln.strip() and not _prints_line(ln.strip(), lines)]
    assert not missing, (f"{page}: `{step}` printed no line like\n  " + "\n  ".join(missing)
                         + f"\nwhat it printed:\n{printed[-4000:]}")


def _output_path(cmd: str) -> str | None:
    words = shlex.split(cmd.split(" #")[0])
    for flag in ("-o", "--output"):
        if flag in words[:-1]:
            return words[words.index(flag) + 1]
    return None


def _stop(proc: subprocess.Popen) -> None:
    """Ctrl-C, as the tutorial says, to the process group this test started; killed if it does not stop."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


def _run_command(cmd: str, cwd: Path, env: dict, monkeypatch, capfd) -> tuple[int, str, str]:
    """Exit code, standard output and standard error of one command line. A plain ``compasscal ...`` line runs in this process
    (``main``, as the console script does: the same code without a second of interpreter start-up per command);
    a line with a pipe or redirection runs in a shell."""
    if cmd.startswith("compasscal ") and not re.search(r"[|<>&;$`]", cmd):
        from compasscal.cli.main import main

        monkeypatch.chdir(cwd)
        capfd.readouterr()
        try:
            rc = main(shlex.split(cmd)[1:])
        except SystemExit as exit_:  # argparse
            rc = exit_.code if isinstance(exit_.code, int) else 2
        captured = capfd.readouterr()
        return rc, captured.out, captured.err
    res = subprocess.run(cmd, shell=True, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    return res.returncode, res.stdout, res.stderr


@pytest.mark.parametrize("page", [p for p in PAGES if "```sh" in (DOCS / p).read_text(encoding="utf-8")])
def test_tutorial_commands_work_as_written(page, tmp_path, monkeypatch, capfd):
    text = (DOCS / page).read_text(encoding="utf-8")
    if "../shared/data" in text and not SHARED.is_dir():
        skip_or_fail(f"{page} uses ../shared/data, which is absent ({SHARED})")
    port = _free_port()
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    env.pop("CI", None)  # the commands run as a user runs them
    background: list[subprocess.Popen] = []
    last: tuple[str, str] | None = None  # the step before an output block, and what it printed
    try:
        for kind, name, body in _steps(text):
            if kind == "output":
                assert last is not None, f"{page}: an output block with no command before it:\n{body}"
                _check_output(page, last[0], body, last[1])
                continue
            last = None
            if kind == "file":
                (tmp_path / name).write_text(body.replace(LIVE_PORT, port), encoding="utf-8")
                continue
            if kind == "python":
                res = subprocess.run([sys.executable, "-"], input=body.replace(LIVE_PORT, port), cwd=tmp_path,
                                     env=env, capture_output=True, text=True, timeout=300)
                assert res.returncode == 0, f"{page}: python block failed:\n{body}\n{res.stderr[-3000:]}"
                last = (body.strip().splitlines()[0], res.stdout + res.stderr)
                continue
            m = EXIT.search(body)
            want = int(m.group(1)) if m else 0
            cmd = EXIT.sub("", body).replace("../shared/data", str(SHARED)).replace(LIVE_PORT, port)
            if cmd.endswith("&"):
                background.append(subprocess.Popen(cmd[:-1], shell=True, cwd=tmp_path, env=env,
                                                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                                   start_new_session=True))
                continue
            rc, out, err = _run_command(cmd, tmp_path, env, monkeypatch, capfd)
            assert rc == want, f"{page}: `{body}` exited {rc}, the page says {want}:\n{err[-3000:]}"
            last = (body, out + err)
            out = _output_path(body)
            if out is not None and want == 0:  # (simulate --scenario vehicle writes <stem>_bench.csv, ...)
                written = (tmp_path / out).exists() or any(tmp_path.glob(Path(out).stem + "_*"))
                assert written, f"{page}: `{body}` did not write {out}"
            if want != 0 and out is not None and "calibrate" in body:
                assert not (tmp_path / out).exists(), f"{page}: `{body}` refused but wrote {out}"
    finally:
        for proc in background:
            _stop(proc)


def test_output_lines_hold_to_the_precision_the_page_prints():
    """The output convention (module docstring): a page's line holds for what was printed when its words are the
    printed ones and each number rounds to the page's; stale figures (the fleet page's 3.00 uT for 30.0 mGauss, 5.02
    for 5.00, the flight page's 2.6 deg for 2.5) do not."""
    printed = ["uav-a: compass 0 (flight): interference term 5.00 mGauss per A, 2.0x its earlier median 2.50",
               "compass 0: model rotation, mounting rotation 2.54 deg", "6 calibrated in 4.27 s: 6 ok rows"]
    holds = ["uav-a: compass 0 (flight): interference term 5.00 mGauss per A, 2.0x its earlier median 2.50",
             "uav-a: compass 0 (flight): interference term 5.0 mGauss per A, 2x its earlier median 2.5",
             "compass 0: model rotation, mounting rotation 2.5 deg", "compass 0:   model rotation, ...",
             "6 calibrated in ... s: 6 ok rows"]
    stale = ["uav-a: compass 0 (flight): interference term 5.02 mGauss per A, 2.0x its earlier median 2.52",
             "compass 0: model rotation, mounting rotation 2.6 deg", "compass 0: model rotation, mounting rotation",
             "compass 0: model sphere, ...", "6 calibrated in ... s: 7 ok rows", "offsets moved 3.00 uT"]
    assert all(_prints_line(line, printed) for line in holds)
    assert not any(_prints_line(line, printed) for line in stale)


def test_ros2_page_maps_the_axes_once_and_says_so_truthfully(tmp_path, monkeypatch, capfd):
    """issue 21: `heading` on the bag warned that the axes differ from the calibration's and then mapped them; the
    API snippet's warning told a Python user to pass --axes. Now the command warns of nothing, and the snippet's
    one warning names the remap it applies, giving the command's heading."""
    text = (DOCS / "tutorials" / "ros2.md").read_text(encoding="utf-8")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    snippet = None
    for kind, name, body in _steps(text):
        if kind == "file":
            (tmp_path / name).write_text(body, encoding="utf-8")
        elif kind == "python":
            snippet = body
        elif kind == "run":
            rc, _, err = _run_command(body, tmp_path, env, monkeypatch, capfd)
            assert rc == 0, err
            if body.startswith("compasscal heading"):
                assert "warning" not in err.lower(), err
                assert "mapped to FRD (--axes flu)" in err
    assert snippet is not None
    res = subprocess.run([sys.executable, "-"], input=snippet, cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    warned = [ln for ln in res.stderr.splitlines() if "Warning" in ln]
    assert len(warned) == 1 and "remap(recording, mag_axes='flu') (Python)" in warned[0], res.stderr
    first_row = (tmp_path / "heading.csv").read_text().splitlines()[:2]
    true_deg = float(first_row[1].split(",")[first_row[0].split(",").index("heading_true_deg")])
    assert res.stdout.startswith(f"true heading {true_deg:.1f} deg"), (res.stdout, true_deg)


# ------------------------------------------------------------------------------------------ reference pages
def test_cli_reference_is_what_the_parsers_give():
    """docs/reference/cli.md is generated from the parsers: regenerate it with
    ``python -m compasscal.cli.reference > docs/reference/cli.md`` after changing an option."""
    from compasscal.cli.reference import cli_reference_markdown

    assert (DOCS / "reference" / "cli.md").read_text(encoding="utf-8") == cli_reference_markdown()


def test_api_reference_pages_mirror_the_package_layout():
    """Each API page is named by the module it documents, in the package's folders (reference/data/calibration.md
    documents compasscal.data.calibration), and every object it names is where it says (the layout of issue 19)."""
    import importlib

    for page in sorted((DOCS / "reference").rglob("*.md")):
        name = page.relative_to(DOCS / "reference").with_suffix("").as_posix()
        if name == "cli":  # generated from the parsers (test_cli_reference_is_what_the_parsers_give)
            continue
        module = "compasscal" if name == "compasscal" else "compasscal." + name.replace("/", ".")
        text = page.read_text(encoding="utf-8")
        assert text.startswith(f"# {module}\n"), page
        targets = re.findall(r"^::: (\S+)$", text, re.M)
        assert targets and targets[0] == module, (page, targets[:1])
        for target in targets:
            parts = target.split(".")
            for cut in range(len(parts), 0, -1):  # the longest importable module, then attributes below it
                try:
                    obj = importlib.import_module(".".join(parts[:cut]))
                except ModuleNotFoundError:
                    continue
                for attribute in parts[cut:]:
                    assert hasattr(obj, attribute), (page, target)
                    obj = getattr(obj, attribute)
                break
            else:
                raise AssertionError(f"{page}: {target} is no module of the package")


def test_api_landing_page_documents_every_top_level_name():
    import compasscal

    text = (DOCS / "reference" / "compasscal.md").read_text(encoding="utf-8")
    for name in compasscal.__all__:
        if name == "__version__":
            continue
        module = compasscal._EXPORTS[name].lstrip(".")
        assert f"::: compasscal.{module}.{name}\n" in text, name


def test_pages_using_shared_data_say_where_to_get_it():
    for page in PAGES:
        text = (DOCS / page).read_text(encoding="utf-8")
        if "../shared/data" in text:
            assert "Where to get these files" in text and "github" in text, page
