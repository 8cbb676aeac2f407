"""No file written by another project is committed: no tracked file is byte-identical to one in ../shared/data.

The recordings, logs and WMM test values stay in ../shared/data and the tests read them there
(tests/_support/shared_data.py). The model coefficient files are excepted: compasscal reads them from the registry
packages that carry the same bytes (compasscal/geomag/NOTICE), so a match there is no copy in this repository.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
from pathlib import Path

from _support.shared_data import REPO_ROOT, SHARED_DATA, skip_or_fail

#: model coefficient files (.COF, .shc) are not compared
COEFFICIENT_SUFFIXES = {".cof", ".shc"}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def shared_index(shared: Path) -> dict[str, str]:
    """sha256 -> path relative to ``shared`` of every non-empty file there except the coefficient files (an empty
    file is nobody's work and would match every empty file)."""
    return {_sha256(p): p.relative_to(shared).as_posix() for p in sorted(shared.rglob("*"))
            if p.is_file() and p.stat().st_size and p.suffix.lower() not in COEFFICIENT_SUFFIXES}


def copies_of_shared(root: Path, names: list[str], index: dict[str, str]) -> list[str]:
    """``"name = ../shared/data/<original>"`` for each of ``names`` (relative to ``root``) whose bytes are in
    ``index``."""
    found = []
    for name in names:
        path = root / name
        if path.is_file() and not path.is_symlink() and path.stat().st_size:
            original = index.get(_sha256(path))
            if original is not None:
                found.append(f"{name} = ../shared/data/{original}")
    return found


def _tracked_files() -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO_ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as err:
        skip_or_fail(f"cannot list the tracked files ({err}): not a git checkout")
    return [name for name in out.decode("utf-8").split("\0") if name]


def test_no_tracked_file_is_a_copy_of_shared_data():
    if not SHARED_DATA.is_dir():
        skip_or_fail(f"../shared/data is absent ({SHARED_DATA}): nothing to compare the tracked files with")
    index = shared_index(SHARED_DATA)
    tracked = _tracked_files()
    assert len(index) >= 10 and len(tracked) >= 10          # the comparison ran over real file sets
    copies = copies_of_shared(REPO_ROOT, tracked, index)
    assert not copies, ("tracked copies of third-party files (delete them; tests read ../shared/data through "
                        "tests/_support/shared_data.py): " + "; ".join(copies))


def test_the_check_finds_a_copy_under_another_name_and_skips_coefficients(tmp_path):
    shared = tmp_path / "shared"
    (shared / "real").mkdir(parents=True)
    (shared / "real" / "log.csv").write_text("t,mx,my,mz\n0,1,2,3\n")
    (shared / "model.COF").write_text("    2025.0  WMM-2025\n")
    (shared / "empty.txt").write_text("")
    repo = tmp_path / "repo"
    repo.mkdir()
    shutil.copy(shared / "real" / "log.csv", repo / "renamed.csv")
    shutil.copy(shared / "model.COF", repo / "WMM.COF")
    (repo / "__init__.py").write_text("")
    (repo / "own.csv").write_text("t,mx,my,mz\n0,1,2,4\n")
    names = ["renamed.csv", "WMM.COF", "__init__.py", "own.csv", "deleted.csv"]
    assert copies_of_shared(repo, names, shared_index(shared)) == ["renamed.csv = ../shared/data/real/log.csv"]
