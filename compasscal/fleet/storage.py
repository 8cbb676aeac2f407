"""Where a fleet's logs are: local paths, or URLs that fsspec understands (``s3://bucket/logs/``, ``gs://...``,
``file:///mnt/logs``, ``memory://`` in tests), each with its filesystem package installed (s3fs, gcsfs, ...).

The readers (pyulog, pymavlink, the CSV reader) need a file on disk, so a task copies a URL's log to a local
temporary file once, hashes and calibrates that copy, and deletes it; a local path is used as it is. Messages name
the URL, never the temporary copy.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import glob
import os
import shutil
import tempfile
from pathlib import Path, PurePosixPath
from typing import Iterator

from ..core.errors import InputError


def is_url(spec: str | os.PathLike) -> bool:
    """True for ``protocol://...`` (fsspec), False for a local path."""
    return "://" in str(spec)


def _fs(url: str):
    try:
        from fsspec.core import url_to_fs
    except ImportError:  # pragma: no cover - fsspec comes with dask (the fleet extra)
        raise InputError(f"{url}: reading URLs needs fsspec: pip install 'compasscal[fleet]'") from None
    try:
        return url_to_fs(url)
    except (ImportError, ValueError) as err:  # an unknown protocol or its package (s3fs, gcsfs, ...) missing
        raise InputError(f"{url}: {' '.join(str(err).split())}") from None


def name_of(path: str) -> str:
    """The file name of a path or URL."""
    return PurePosixPath(path.split("://", 1)[1]).name if is_url(path) else Path(path).name


def folder_of(path: str) -> str:
    """The name of the folder a path or URL is in (the vehicle, when the log names none)."""
    return (PurePosixPath(path.split("://", 1)[1]).parent.name if is_url(path) else Path(path).parent.name) or "."


def find(spec: str, suffixes: tuple[str, ...]) -> dict[str, tuple[int | None, int | None]]:
    """Every file with one of ``suffixes`` below a folder (recursively), the files a glob matches (``**``
    recurses), or one file, as {path or URL: (size, mtime ns)}, sorted. A URL's listing brings the sizes and
    times with it: an object store is asked once per folder, not once per log."""
    keep = lambda name: Path(name_of(name)).suffix.lower() in suffixes  # noqa: E731
    if not is_url(spec):
        p = Path(spec)
        if p.is_dir():
            found = [str(f) for f in p.rglob("*") if f.is_file()]
        elif p.is_file():
            found = [spec]
        elif glob.has_magic(spec):
            found = [f for f in glob.glob(spec, recursive=True) if os.path.isfile(f)]
        else:
            raise InputError(f"{spec}: no such folder, file or glob")
        return {f: stamp(f) for f in sorted(found) if keep(f)}
    fs, root = _fs(spec)
    try:
        if glob.has_magic(root):
            infos = fs.glob(root, detail=True)
        elif fs.isdir(root):
            infos = fs.find(root, detail=True)
        elif fs.isfile(root):
            infos = {root: fs.info(root)}
        else:
            raise InputError(f"{spec}: no such folder, file or glob")
    except OSError as err:
        raise InputError(f"{spec}: cannot list it: {' '.join(str(err).split())}") from None
    files = {fs.unstrip_protocol(k): _stamp_of(v) for k, v in infos.items() if v.get("type", "file") == "file"}
    return {k: files[k] for k in sorted(files) if keep(k)}


def _ns(value) -> int | None:
    """A modification time as fsspec filesystems give it (datetime, epoch seconds or an ISO string) in ns."""
    if isinstance(value, _dt.datetime):
        return int(value.timestamp() * 1e9)
    if isinstance(value, (int, float)):
        return int(value * 1e9)
    if isinstance(value, str):
        try:
            return int(_dt.datetime.fromisoformat(value.replace("Z", "+00:00")).timestamp() * 1e9)
        except ValueError:
            return None
    return None


def stamp(path: str) -> tuple[int | None, int | None]:
    """(size in bytes, modification time in ns), or (None, None) when they cannot be read: a file whose stamp
    matches the dataset's keeps its SHA-256 and is not read again."""
    try:
        if not is_url(path):
            st = os.stat(path)
            return st.st_size, st.st_mtime_ns
        fs, root = _fs(path)
        return _stamp_of(fs.info(root))
    except (OSError, InputError):
        return None, None


def _stamp_of(info: dict) -> tuple[int | None, int | None]:
    """(size, mtime ns) from an fsspec info dict (each filesystem names the time differently)."""
    mtime = next((info[k] for k in ("mtime", "LastModified", "updated", "last_modified", "created") if k in info),
                 None)
    size = info.get("size")
    return (int(size) if size is not None else None), _ns(mtime)


@contextlib.contextmanager
def local_file(path: str) -> Iterator[str]:
    """A path on this machine with the log's content: the path itself, or a temporary copy of a URL's file (under
    the URL's own file name, so suffix-based format detection works), deleted afterwards."""
    if not is_url(path):
        yield path
        return
    fs, root = _fs(path)
    folder = tempfile.mkdtemp(prefix="compasscal-fleet-")
    try:
        local = os.path.join(folder, name_of(path))
        with fs.open(root, "rb") as src, open(local, "wb") as dst:
            shutil.copyfileobj(src, dst, 1 << 20)
        yield local
    finally:
        shutil.rmtree(folder, ignore_errors=True)
