"""The bad-input tests' check of a CLI refusal: one line on stderr, no traceback, naming the given words."""

from __future__ import annotations


def one_line(capsys, *words) -> str:
    """The single stderr line the command printed (asserted: one line, no traceback, every word of ``words`` in it)."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for word in words:
        assert word in err[0], err
    return err[0]
