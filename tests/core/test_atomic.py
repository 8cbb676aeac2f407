import os
import signal
import stat
import subprocess
import sys
import textwrap

import pytest

from compasscal.core.atomic import (atomic_open, check_output, check_output_dir, remove_stale_temporaries,
                               write_text_atomic)
from compasscal.core.errors import InputError


def test_failure_leaves_neither_file_nor_temporary(tmp_path):
    target = tmp_path / "out.json"
    with pytest.raises(RuntimeError):
        with atomic_open(target) as handle:
            handle.write("half")
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_old_file_survives_a_failed_rewrite(tmp_path):
    target = tmp_path / "cal.json"
    write_text_atomic(target, "old")
    with pytest.raises(RuntimeError):
        with atomic_open(target) as handle:
            handle.write("new but incomplete")
            raise RuntimeError
    assert target.read_text() == "old" and len(list(tmp_path.iterdir())) == 1


def test_permissions_are_those_of_an_ordinary_file(tmp_path):
    target = tmp_path / "report.html"
    write_text_atomic(target, "x")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask


def test_permissions_of_a_replaced_file_are_kept(tmp_path):
    target = tmp_path / "cal.json"
    target.write_text("old")
    target.chmod(0o640)
    write_text_atomic(target, "new")
    assert target.read_text() == "new" and stat.S_IMODE(target.stat().st_mode) == 0o640


def test_directory_target_refused(tmp_path):
    with pytest.raises(InputError, match="is a directory"):
        write_text_atomic(tmp_path, "x")


def test_symlink_is_written_through_to_its_target(tmp_path):
    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    write_text_atomic(link, "new")
    assert link.is_symlink() and real.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "real.json"]


def test_dangling_symlink_creates_its_target(tmp_path):
    link = tmp_path / "link.json"
    link.symlink_to(tmp_path / "later.json")
    write_text_atomic(link, "x")
    assert link.is_symlink() and (tmp_path / "later.json").read_text() == "x"


def test_fifo_and_device_refused_and_left_alone(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match="FIFO"):
        write_text_atomic(fifo, "x")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    with pytest.raises(InputError, match="character device"):
        write_text_atomic("/dev/null", "x")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_read_only_file_refused_even_as_root(tmp_path):
    target = tmp_path / "locked.json"
    target.write_text("keep me")
    target.chmod(0o444)
    with pytest.raises(InputError, match="read-only"):
        write_text_atomic(target, "x")
    assert target.read_text() == "keep me"


def test_missing_folder_refused(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        check_output(tmp_path / "no" / "such.json")


def test_output_that_is_an_input_refused_by_path_link_or_inode(tmp_path):
    rec = tmp_path / "rec.csv"
    rec.write_text("mx,my,mz\n1,2,3\n")
    alias = tmp_path / "alias.csv"
    os.link(rec, alias)
    link = tmp_path / "sym.csv"
    link.symlink_to(rec)
    for out in (rec, tmp_path / "." / "rec.csv", alias, link):
        with pytest.raises(InputError, match="also an input"):
            check_output(out, inputs=[str(rec)])
    check_output(tmp_path / "other.csv", inputs=[str(rec)])


def test_report_dir_that_is_a_file_refused(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="not a directory"):
        check_output_dir(tmp_path / "file")
    with pytest.raises(InputError, match="not a directory"):
        check_output_dir(tmp_path / "file" / "sub")
    check_output_dir(tmp_path / "new" / "deeper")  # created by the writer


def test_stale_named_temporary_removed_live_one_kept(tmp_path):
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = int(done.stdout)
    stale = tmp_path / f".cal.json.0123abcd.compasscal-{dead}.tmp"
    live = tmp_path / f".cal.json.0123abcd.compasscal-{os.getpid()}.tmp"
    other = tmp_path / ".someone-elses.tmp"
    for p in (stale, live, other):
        p.write_text("x")
    assert remove_stale_temporaries(tmp_path) == [stale]
    assert live.exists() and other.exists() and not stale.exists()


@pytest.mark.skipif(not hasattr(os, "O_TMPFILE"), reason="O_TMPFILE is Linux only")
def test_sigkill_while_writing_leaves_no_temporary(tmp_path):
    script = textwrap.dedent(f"""
        import os, signal
        from compasscal.core.atomic import atomic_open
        with atomic_open({str(tmp_path / 'big.csv')!r}) as h:
            h.write("x" * 1_000_000)
            h.flush()
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    done = subprocess.run([sys.executable, "-c", script])
    assert done.returncode == -signal.SIGKILL
    assert list(tmp_path.iterdir()) == []
