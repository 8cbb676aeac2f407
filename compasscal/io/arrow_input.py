"""Text handed to pyarrow's CSV reader in memory pyarrow owns, so that no Arrow thread needs the GIL to let it go.

``pyarrow.csv.read_csv(pa.py_buffer(view))`` wraps the Python buffer in an ``arrow::py::PyBuffer``. With
``use_threads=True`` the reader (``AsyncThreadedTableReader``, holding the ``BufferReader`` over it) is released
last by a thread-pool worker, in a completion callback that may run after ``read_csv`` has returned; the last
release runs ``~PyBuffer``, which takes the GIL (``PyGILState_Ensure``). When the program is already exiting (a
user error found right after the read: ``compasscal calibrate`` of readings ~1e301 exits 2 at once), the worker
takes the GIL after ``Py_FinalizeEx`` has started, so Python ends that thread (``PyThread_exit_thread`` in
``take_gil``); the unwind through the ``noexcept`` destructor calls ``std::terminate``: "terminate called without an
active exception", SIGABRT, exit 134 (core dump of such a run, 2026-12-24: thread stack ``~BufferReader`` ->
``~PyBuffer`` -> ``PyGILState_Ensure`` -> ``take_gil`` -> ``pthread_exit`` -> ``std::terminate``; apache/arrow
issue 36389 names the same cause). It happened in about 1 run in 5 under CPU load, when the worker was descheduled
between finishing the table and dropping the reader.

A buffer pyarrow allocated needs no GIL to be freed, whichever thread frees it and whenever: the text is copied
into one (a memcpy, ~1 ms per 10 MB, against ~40 ms of parsing per 10 MB), or read from the file straight into one
(``read_owned``: no copy at all).
"""

from __future__ import annotations


def arrow_owned(view: memoryview | bytes, memory_pool=None):
    """``view``'s bytes in a pyarrow buffer allocated from ``memory_pool`` (pyarrow's default when None)."""
    import pyarrow as pa

    src = memoryview(view).cast("B")
    buf = pa.allocate_buffer(src.nbytes, memory_pool=memory_pool)
    memoryview(buf).cast("B")[:] = src
    return buf


def read_owned(handle, carry: bytes, size: int, memory_pool=None):
    """A pyarrow buffer holding ``carry`` and then up to ``size`` bytes read from ``handle`` (binary, unbuffered or
    not) straight into it, and the count of bytes it holds (fewer than ``len(carry) + size`` only at the file's end):
    the file's text is never a Python bytes object nor copied (``arrow_owned`` of ``handle.read``'s bytes copies
    them twice: the read's bytes, then into pyarrow's memory)."""
    import pyarrow as pa

    buf = pa.allocate_buffer(len(carry) + size, memory_pool=memory_pool)
    view = memoryview(buf).cast("B")
    view[:len(carry)] = carry
    filled = len(carry)
    while filled < view.nbytes:
        got = handle.readinto(view[filled:])
        if not got:
            break
        filled += got
    view.release()
    return buf, filled
