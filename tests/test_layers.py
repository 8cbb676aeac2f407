"""The architecture, kept honest: every module imports only its own layer or lower ones, and nothing imports in a
cycle. Layers (low to high): 0 foundations, 1 data, 2 estimation and physics, 3 workflows, 4 presentation.

Imports are read with ``ast`` (also those inside functions: a late import is still a dependency). Third-party
imports are not judged here. ``compasscal/__init__.py`` is the public facade and may import any layer.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = REAL_PACKAGE = Path(__file__).resolve().parents[1] / "compasscal"

#: one layer per top-level folder: the tree reads as the layers (``test_top_level_is_folders`` keeps it so)
LAYERS = {
    "compasscal._version": 0, "compasscal.core": 0, "compasscal.geometry": 0,
    "compasscal.data": 1, "compasscal.io": 1, "compasscal.geomag": 1,
    "compasscal.estimators": 2, "compasscal.quality": 2, "compasscal.simulation": 2,
    "compasscal.pipeline": 3, "compasscal.heading": 3, "compasscal.vehicle": 3, "compasscal.flight": 3,
    "compasscal.live": 3, "compasscal.fleet": 3,
    "compasscal.export": 4, "compasscal.report": 4, "compasscal.cli": 4,
}
#: the public facade, and ``python -m compasscal``'s entry point (it runs the command line, nothing imports it)
FACADE = {"compasscal", "compasscal.__main__"}
MAX_MODULE_LINES = 500


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def layer_of(name: str) -> int | None:
    best = None
    for prefix, layer in LAYERS.items():
        if (name == prefix or name.startswith(prefix + ".")) and (best is None or len(prefix) > len(best[0])):
            best = (prefix, layer)
    return None if best is None else best[1]


def project_imports(path: Path) -> set[str]:
    """Every compasscal module that ``path`` imports (relative imports resolved; ``from pkg import mod`` counted as
    the submodule when it is one)."""
    name = module_name(path)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "compasscal")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "compasscal":
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                out.add(sub if (PACKAGE.parent / Path(*sub.split("."))).with_suffix(".py").exists()
                        or (PACKAGE.parent / Path(*sub.split("."))).is_dir() else target)
    out.discard(name)
    return out


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
GRAPH = {name: project_imports(path) for name, path in MODULES.items()}


def test_every_module_has_a_layer():
    assert [n for n in MODULES if n not in FACADE and layer_of(n) is None] == []


@pytest.mark.parametrize("name", sorted(n for n in MODULES if n not in FACADE))
def test_imports_only_its_own_layer_or_lower(name):
    mine = layer_of(name)
    upward = sorted(t for t in GRAPH[name] if t not in FACADE and (layer_of(t) or 0) > mine)
    assert upward == [], f"{name} (layer {mine}) imports upward: {upward}"
    assert not (GRAPH[name] & FACADE) or name.startswith("compasscal.cli"), \
        f"{name} imports the package facade (import the module itself)"


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Import cycles by depth-first search, package ``__init__`` cycles included: a package importing its own
    submodules (re-exports in its ``__init__``) is an edge like any other, so a submodule that imports its
    package's ``__init__`` back, directly or through other modules, closes a cycle. Only the public facade
    (``compasscal/__init__.py``) is left out."""
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for t in sorted(graph.get(n, ())):
            if t not in graph or t in FACADE:
                continue
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)
    return cycles


def test_no_import_cycles():
    assert find_cycles(GRAPH) == []


def test_cycle_finder_finds_a_cycle_and_ignores_reexports():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert find_cycles({"p": {"p.m"}, "p.m": set()}) == []


def test_cycle_finder_counts_package_init_cycles():
    # a submodule importing a name from its own package's __init__, which imports the submodule back
    assert find_cycles({"p": {"p.m"}, "p.m": {"p"}}) == [["p", "p.m", "p"]]
    # ... also through a sibling
    assert find_cycles({"p": {"p.a"}, "p.a": {"p.b"}, "p.b": {"p"}}) == [["p", "p.a", "p.b", "p"]]


def test_no_module_is_too_long():
    long = {n: len(p.read_text(encoding="utf-8").splitlines()) for n, p in MODULES.items()}
    assert {n: k for n, k in long.items() if k > MAX_MODULE_LINES} == {}


def test_imports_inside_functions_count(tmp_path):
    # a late import is still a dependency: the check must not be dodged by moving an import into a function
    pkg = tmp_path / "compasscal"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "quality.py").write_text("def f():\n    from .pipeline import run_calibration\n")
    (pkg / "pipeline.py").write_text("")
    globals()["PACKAGE"] = pkg  # project_imports resolves paths against PACKAGE
    try:
        assert project_imports(pkg / "quality.py") == {"compasscal.pipeline"}
    finally:
        globals()["PACKAGE"] = REAL_PACKAGE


def test_top_level_is_folders():
    """Besides the facade and the version, every module sits in a folder that is one layer (issue 19)."""
    loose = sorted(p.name for p in PACKAGE.glob("*.py") if p.name not in {"__init__.py", "_version.py", "__main__.py"})
    assert loose == []
    folders = sorted(p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists())
    assert sorted(k.split(".")[1] for k in LAYERS if k != "compasscal._version") == folders
