"""Atomic file output: a reader never sees a half-written file, and a failure leaves no file behind.

What ``atomic_open`` guarantees, and why:

* the file appears under its name only complete (written to a temporary in the same folder, then renamed);
* a symlink at the path is written *through*: its target is replaced, the link stays (replacing the link itself
  would leave the file it points to stale);
* FIFOs, devices, sockets and directories are refused (a rename would turn ``/dev/full`` into a JSON file), and so
  is a read-only file (root may rename over it, but its mode says "do not change me");
* the permissions of a file being replaced are kept; a new file gets those of an ordinary ``open()``;
* the temporary cannot outlive the process on Linux: it is an anonymous ``O_TMPFILE`` inode that gets a name
  (``linkat``) only to be renamed over the target. Elsewhere, or on a file system without ``O_TMPFILE``, it is named
  ``.<name>.<random>.compasscal-<pid>.tmp`` and any such file whose process is gone is removed by the next write
  into that folder (a SIGKILL cannot be caught).

What has been put in place is remembered (``delivered``), so that a Ctrl-C or SIGTERM that arrives after a rename
is reported truthfully ("interrupted after writing ..."), and a rename in progress is visible (``committing``): the
CLI's signal handler defers a signal that lands between the rename and its record.

``check_output`` runs the same checks without writing, so a command can check every output path before it writes
the first one (and refuse an output that is one of its inputs).
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import re
import secrets
import stat
import tempfile
from pathlib import Path
from typing import IO, Iterable, Iterator

from .errors import InputError

#: marks our named temporaries (with the writer's pid) so a later run can tell a stale one from someone's file
TMP_TAG = "compasscal"
_TMP_NAME = re.compile(r"^\..+\.[0-9a-f]{8}\." + TMP_TAG + r"-(\d+)\.tmp$")
_PROC_FD = "/proc/self/fd"

#: tests only: seconds to pause right after a rename (the window in which a signal used to be misreported)
PAUSE_ENV = "COMPASSCAL_TEST_PAUSE_AFTER_RENAME_S"
_delivered: list[str] = []
_committing = False

_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def output_target(path: str | os.PathLike) -> Path:
    """The file that writing ``path`` creates or replaces: the final target of a symlink (chain), else ``path``."""
    return Path(os.path.realpath(os.fspath(path)))


#: the output name that means standard output (as calibrate -o - always had it)
STDOUT = "-"
#: how ``delivered`` names standard output
STDOUT_SHOWN = "standard output"


def is_stdout(path: str | os.PathLike | None) -> bool:
    """``-``: standard output, not a file named "-" (write ./- for that)."""
    return path is not None and os.fspath(path) == STDOUT


def check_output(path: str | os.PathLike, inputs: Iterable[str | os.PathLike] = ()) -> Path:
    """Refuse (InputError, one line naming the fix) an output path that cannot be written atomically, or that is
    one of ``inputs`` (by resolved path or inode: writing it would destroy the input). Returns the target.
    ``-`` is standard output: always writable, never an input (a ``-`` input is standard input)."""
    shown = os.fspath(path)
    if not shown:
        raise InputError("the output file name is empty")
    if is_stdout(shown):
        return Path(STDOUT)
    target = output_target(path)
    try:  # the path itself, followed: /dev/stdout resolves to "pipe:[N]", which has no name to stat
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InputError(f"{shown}: cannot be written ({exc.strerror})") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"{shown}: is a directory; give a file name to write")
        for test, kind in _KINDS:
            if test(st.st_mode):
                raise InputError(f"{shown}: is {kind}, not a regular file; compasscal writes regular files only "
                                 "(atomically, by rename): give a file name")
        if not st.st_mode & 0o222 or not os.access(target, os.W_OK):
            raise InputError(f"{shown}: the file is read-only; make it writable (chmod u+w) or write elsewhere")
    for source in inputs:
        if source is not None and _same_file(target, source):
            raise InputError(f"{shown}: is also an input ({os.fspath(source)}); writing it would destroy the "
                             "input: give another output name")
    if not target.parent.is_dir():
        raise InputError(f"{shown}: the folder {target.parent} does not exist; create it first")
    _require_writable(shown, target.parent)
    return target


def check_output_dir(path: str | os.PathLike) -> Path:
    """Refuse a directory to be written into (``--report DIR``) that is a file or cannot be created or written."""
    shown = os.fspath(path)
    directory = Path(os.path.realpath(shown))
    existing = directory
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise InputError(f"{shown}: {existing} exists and is not a directory; give a folder for the report")
    _require_writable(shown, existing)
    _require_creatable(shown, existing)
    return directory


def _require_creatable(shown: str, folder: Path) -> None:
    """A folder made and removed at once: os.access says yes to root everywhere, also in /proc or on a read-only
    mount, where the report's own mkdir would fail only after the work (and after the other outputs)."""
    try:
        os.rmdir(tempfile.mkdtemp(prefix=f".{TMP_TAG}-check-", dir=folder))
    except OSError as err:
        raise InputError(f"{shown}: cannot create a folder in {folder} ({err.strerror or err}); give a folder "
                         "you can write") from None


def _require_writable(shown: str, folder: Path) -> None:
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{shown}: cannot write in {folder} (permission denied)")


def _same_file(target: Path, source: str | os.PathLike) -> bool:
    if output_target(source) == target:
        return True
    try:
        return os.path.samefile(target, source)  # hard links, bind mounts
    except OSError:
        return False


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open a temporary file beside ``path``'s target; put it in place only if the block finishes without error.
    ``-``: standard output, which receives the text only once the block has finished (a failure writes nothing)."""
    if is_stdout(path):
        with _stdout_when_done(mode, **kwargs) as handle:
            yield handle
        return
    target = check_output(path)
    try:
        mode_bits = stat.S_IMODE(os.stat(target).st_mode)  # keep the permissions of the file we replace
    except FileNotFoundError:
        mode_bits = 0o666 & ~_umask()
    remove_stale_temporaries(target.parent)
    fd, tmp_name = _temporary(target)
    try:
        os.fchmod(fd, mode_bits)
        with os.fdopen(fd, mode, closefd=False, **kwargs) as handle:
            yield handle
            handle.flush()
            os.fsync(fd)
        if tmp_name is None:  # anonymous inode: give it a name only now, and rename it at once
            tmp_name = _link_name(target)
            _link_anonymous(fd, tmp_name)
        _commit(tmp_name, target, os.fspath(path))
        tmp_name = None
        _fsync_dir(target.parent)
        _pause_after_rename()
    finally:
        os.close(fd)
        if tmp_name is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp_name)


@contextlib.contextmanager
def _stdout_when_done(mode: str, **kwargs) -> Iterator[IO]:
    """A private temporary file, copied to standard output when the block finishes without error (a refusal
    found after the last row, as apply's magnitude check, then leaves standard output empty, as a file's rename
    leaves no file)."""
    import shutil
    import sys
    import tempfile

    with tempfile.TemporaryFile("w+b") as raw:
        wrapper = io.TextIOWrapper(raw, **kwargs) if "b" not in mode else None
        handle: IO = raw if wrapper is None else wrapper
        yield handle
        handle.flush()
        raw.seek(0)
        sys.stdout.flush()   # what the command printed before comes first
        out = getattr(sys.stdout, "buffer", None)
        if out is not None:
            shutil.copyfileobj(raw, out)
            out.flush()
        else:   # a text-only stream (a test's capture): decoded as written
            sys.stdout.write(raw.read().decode(kwargs.get("encoding") or "utf-8"))
            sys.stdout.flush()
        if wrapper is not None:
            wrapper.detach()   # the temporary is closed by its own block
        _delivered.append(STDOUT_SHOWN)


def _commit(tmp_name: str, target: Path, shown: str) -> None:
    """Rename into place and record it as one step for a signal handler that checks ``committing``."""
    global _committing
    _committing = True
    try:
        os.replace(tmp_name, target)
        _delivered.append(shown)
    finally:
        _committing = False


def committing() -> bool:
    """True between a rename into place and its record in ``delivered`` (a signal then is deferred, not raised)."""
    return _committing


def delivered() -> tuple[str, ...]:
    """The outputs put in place (complete) since ``forget_delivered``, as the caller named them."""
    return tuple(_delivered)


def forget_delivered() -> None:
    """Start a new record of ``delivered`` outputs (a command run in a process that ran others)."""
    _delivered.clear()


def _pause_after_rename() -> None:
    pause = os.environ.get(PAUSE_ENV)
    if pause:
        import time
        time.sleep(float(pause))


def _temporary(target: Path) -> tuple[int, str | None]:
    """(fd, name): an anonymous O_TMPFILE inode (name None) where the system has it, else a named temporary."""
    folder = target.parent
    if hasattr(os, "O_TMPFILE") and os.path.isdir(_PROC_FD):
        try:
            return os.open(folder, os.O_TMPFILE | os.O_WRONLY, 0o600), None
        except OSError as exc:
            if exc.errno not in (errno.EOPNOTSUPP, errno.EISDIR, errno.EINVAL, errno.ENOENT):
                raise _named_error(exc, target) from None
    name = _link_name(target)
    try:
        return os.open(name, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600), name
    except OSError as exc:
        raise _named_error(exc, target) from None


def _link_anonymous(fd: int, name: str) -> None:
    """linkat(/proc/self/fd/N, name, AT_SYMLINK_FOLLOW); os.link uses linkat (not link) only with a dir fd."""
    dir_fd = os.open(os.path.dirname(name), os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.link(f"{_PROC_FD}/{fd}", os.path.basename(name), dst_dir_fd=dir_fd, follow_symlinks=True)
    finally:
        os.close(dir_fd)


def _named_error(exc: OSError, target: Path) -> OSError:
    # name the file the user asked for, not our temporary one
    return OSError(exc.errno, f"cannot write here ({exc.strerror})", str(target))


def _link_name(target: Path) -> str:
    return str(target.parent / f".{target.name}.{secrets.token_hex(4)}.{TMP_TAG}-{os.getpid()}.tmp")


def remove_stale_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Remove our named temporaries in ``folder`` whose writing process no longer exists (killed by SIGKILL or a
    power cut before it could clean up); returns what was removed. Files of running processes are left alone."""
    removed: list[Path] = []
    try:
        names = [n for n in os.listdir(folder) if n.endswith(".tmp") and f".{TMP_TAG}-" in n]
    except OSError:
        return removed
    for name in names:
        match = _TMP_NAME.match(name)
        if not match or _alive(int(match.group(1))):
            continue
        path = Path(folder) / name
        with contextlib.suppress(OSError):
            path.unlink()
            removed.append(path)
    return removed


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists but is not ours (EPERM)
        return True
    return True


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    with atomic_open(path, "w", encoding="utf-8", newline="") as handle:
        handle.write(text)


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_open(path, "wb") as handle:
        handle.write(data)
