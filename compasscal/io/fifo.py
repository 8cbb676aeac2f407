"""Opening a FIFO (named pipe) without hanging: ``open()`` blocks until a writer opens the other end, forever when
none ever does (a typo, a producer that has not started). Here a named FIFO is opened without blocking and given
``WRITER_WAIT_S`` for its first bytes; then it is read as any stream. Anonymous pipes are opened as before."""

from __future__ import annotations

import os
import select
import stat
from typing import BinaryIO

from ..core.errors import InputError

#: how long a FIFO may stay silent before its first bytes (a writer that is about to start has them out by then)
WRITER_WAIT_S = 5.0


def open_stream(path: str | os.PathLike, wait_s: float | None = None) -> BinaryIO:
    """``open(path, "rb")``, except that a FIFO that gives nothing within ``wait_s`` (no writer, or a silent one)
    is an InputError instead of a hang."""
    try:
        is_fifo = stat.S_ISFIFO(os.stat(path).st_mode)
    except OSError:
        is_fifo = False
    # an anonymous pipe (/dev/stdin, a shell's <(...)) has its writer already, however slow: only a named FIFO waits
    if not is_fifo or "pipe:[" in os.path.realpath(path):
        return open(path, "rb")
    wait_s = WRITER_WAIT_S if wait_s is None else wait_s
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # returns at once, writer or not
    try:
        poller = select.poll()
        poller.register(fd, select.POLLIN)
        if not poller.poll(wait_s * 1000.0):
            raise InputError(f"{os.fspath(path)}: a FIFO (named pipe) that gave nothing in {wait_s:g} s (no program "
                             "writes to it?): start the writer first, or save the data to a file and read that")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
