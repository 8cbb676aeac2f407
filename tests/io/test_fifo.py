"""A named FIFO as input (issue 22): no writer is one line after a few seconds, not a hang; a writer that starts
late is read as before; an anonymous pipe is not timed."""

from __future__ import annotations

import os
import threading
import time

import pytest

import compasscal.io.fifo as fifo
from compasscal.cli.main import main
from compasscal.core.errors import InputError

pytestmark = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs named pipes")


@pytest.fixture
def pipe(tmp_path, monkeypatch):
    monkeypatch.setattr(fifo, "WRITER_WAIT_S", 0.5)
    path = tmp_path / "rec.fifo"
    os.mkfifo(path)
    return path


def test_fifo_without_a_writer_is_refused_after_the_wait(pipe):
    start = time.monotonic()
    with pytest.raises(InputError, match="gave nothing in 0.5 s"):
        fifo.open_stream(pipe)
    assert 0.4 < time.monotonic() - start < 5.0


def test_cli_one_line_exit_2(pipe, capsys):
    assert main(["calibrate", str(pipe)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "FIFO" in err[0] and "start the writer first" in err[0], err


def test_a_writer_that_starts_late_is_read(pipe, tmp_path):
    payload = b"t,mx,my,mz\n0,1,2,3\n"

    def writer():
        time.sleep(0.2)
        with open(pipe, "wb") as handle:
            handle.write(payload)
    thread = threading.Thread(target=writer)
    thread.start()
    with fifo.open_stream(pipe) as handle:
        assert handle.read() == payload
    thread.join()


def test_an_anonymous_pipe_is_not_timed(monkeypatch):
    monkeypatch.setattr(fifo, "WRITER_WAIT_S", 0.01)
    read_end, write_end = os.pipe()
    try:
        def writer():
            time.sleep(0.2)  # longer than the wait: an anonymous pipe has its writer, however slow
            os.write(write_end, b"abc")
            os.close(write_end)
        thread = threading.Thread(target=writer)
        thread.start()
        with fifo.open_stream(f"/proc/self/fd/{read_end}") as handle:
            assert handle.read() == b"abc"
        thread.join()
    finally:
        os.close(read_end)
