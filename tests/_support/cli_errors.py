"""The bad-input tests' check of a CLI refusal: one line on stderr, no traceback, naming the given words."""

from __future__ import annotations


def one_line(capsys, *words) -> str:
    """The single stderr line the command printed (asserted: one line, no traceback, every word of ``words`` in it)."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for word in words:
        assert word in err[0], err
    return err[0]


def run_told(argv, capsys) -> tuple[int, str]:
    """Exit code of ``compasscal argv`` and what the user reads on standard error, warnings included (pytest
    records them in-process)."""
    import warnings

    from compasscal.cli.main import main

    capsys.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = main(argv)
    return code, capsys.readouterr().err + "".join(f"warning: {w.message}\n" for w in caught)
