"""``cli.flight.reuse_freed_memory``: the allocator setting ``compasscal flight`` makes before it reads a log (issue
23) raises the mapping threshold before the trimming one, sets the trimming one only where the first took, and does
nothing where there is no glibc."""

import ctypes

from compasscal.cli import flight


class _Libc:
    def __init__(self, answers):
        self.calls, self.answers = [], list(answers)

    def mallopt(self, param, value):
        self.calls.append((param, value))
        return self.answers.pop(0)


def test_mapping_threshold_first_then_trimming(monkeypatch):
    libc = _Libc([1, 1])
    monkeypatch.setattr(ctypes, "CDLL", lambda name: libc)
    assert flight.reuse_freed_memory() is True
    assert [p for p, _ in libc.calls] == [flight._M_MMAP_THRESHOLD, flight._M_TRIM_THRESHOLD]
    assert all(v >= 1 << 29 for _, v in libc.calls)


def test_no_trimming_threshold_where_the_mapping_one_is_refused(monkeypatch):
    libc = _Libc([0])
    monkeypatch.setattr(ctypes, "CDLL", lambda name: libc)
    assert flight.reuse_freed_memory() is False
    assert [p for p, _ in libc.calls] == [flight._M_MMAP_THRESHOLD]


def test_nothing_without_glibc(monkeypatch):
    def missing(name):
        raise OSError(f"{name}: cannot open shared object file")
    monkeypatch.setattr(ctypes, "CDLL", missing)
    assert flight.reuse_freed_memory() is False
