"""Outputs never destroy inputs, special files or read-only files, and a failure never follows a delivered file."""

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from compasscal.cli.main import EXIT_TERMINATED, main

LOGS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "logs"


def digest(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("outputs")
    rec = folder / "rec.csv"
    assert main(["simulate", "--motion", "sphere", "-n", "600", "--seed", "4", "-o", str(rec)]) == 0
    cal = folder / "cal.json"
    assert main(["calibrate", str(rec), "-o", str(cal)]) == 0
    return rec, cal


def one_error_line(capsys, *words):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for word in words:
        assert word in err[0], err
    return err[0]


@pytest.mark.parametrize("command", ["calibrate", "apply-cal", "apply-rec", "heading-cal", "heading-rec",
                                     "export", "extract"])
def test_output_equal_to_an_input_is_refused(files, tmp_path, capsys, command):
    rec, cal = files
    alias = tmp_path / "alias"
    alias.symlink_to(rec if command.endswith("rec") or command in ("calibrate", "extract") else cal)
    argv = {"calibrate": ["calibrate", str(rec), "-o", str(alias)],
            "apply-cal": ["apply", str(cal), str(rec), "-o", str(alias)],
            "apply-rec": ["apply", str(cal), str(rec), "-o", str(alias)],
            "heading-cal": ["heading", str(rec), "--cal", str(cal), "-o", str(alias)],
            "heading-rec": ["heading", str(rec), "--cal", str(cal), "-o", str(alias)],
            "export": ["export", str(cal), "--format", "json", "-o", str(alias)],
            "extract": ["extract", str(rec), "-o", str(alias)]}[command]
    before = digest(rec), digest(cal)
    capsys.readouterr()
    assert main(argv) == 2
    one_error_line(capsys, "also an input")
    assert (digest(rec), digest(cal)) == before


def test_fifo_device_directory_and_read_only_outputs_refused(files, tmp_path, capsys):
    _, cal = files
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    locked = tmp_path / "locked.param"
    locked.write_text("mine")
    locked.chmod(0o444)
    for out, word in ((fifo, "FIFO"), ("/dev/full", "character device"), (tmp_path, "directory"),
                      (locked, "read-only")):
        assert main(["export", str(cal), "--format", "ardupilot", "-o", str(out)]) == 2
        one_error_line(capsys, word)
    assert Path("/dev/full").is_char_device()
    assert locked.read_text() == "mine" and Path(fifo).is_fifo()


def test_symlink_output_is_written_through(files, tmp_path):
    _, cal = files
    real = tmp_path / "real.param"
    link = tmp_path / "link.param"
    link.symlink_to(real)
    assert main(["export", str(cal), "--format", "ardupilot", "--allow-rotation-loss", "-o", str(link)]) == 0
    assert link.is_symlink() and "COMPASS_OFS_X" in real.read_text()


def test_report_path_that_is_a_file_is_refused_before_the_calibration_is_written(files, tmp_path, capsys):
    rec, _ = files
    blocker = tmp_path / "report"
    blocker.write_text("a file")
    out = tmp_path / "new.json"
    assert main(["calibrate", str(rec), "-o", str(out), "--report", str(blocker)]) == 2
    one_error_line(capsys, "not a directory")
    assert not out.exists()


def test_missing_output_folder_refused_before_reading(files, tmp_path, capsys):
    rec, cal = files
    assert main(["apply", str(cal), str(rec), "-o", str(tmp_path / "nope" / "x.csv")]) == 2
    one_error_line(capsys, "does not exist")


def test_extract_sidecar_checked_before_the_table_is_written(files, tmp_path, capsys):
    rec, _ = files
    out = tmp_path / "table.csv"
    (tmp_path / "table.csv.meta.json").mkdir()
    assert main(["extract", str(rec), "-o", str(out)]) == 2
    one_error_line(capsys, "directory")
    assert not out.exists()


def test_sigterm_while_writing_removes_the_temporary_and_exits_143(files, tmp_path, capsys, monkeypatch):
    rec, cal = files
    from compasscal.core import atomic  # write_table imports atomic_open when it writes

    original = atomic.atomic_open

    def killed_midway(path, mode="w", **kwargs):
        cm = original(path, mode, **kwargs)

        class Wrapper:
            def __enter__(self):
                handle = cm.__enter__()
                handle.write("t,mx\n")
                os.kill(os.getpid(), signal.SIGTERM)  # delivered now: the handler raises here
                return handle

            def __exit__(self, *exc):
                return cm.__exit__(*exc)
        return Wrapper()

    monkeypatch.setattr(atomic, "atomic_open", killed_midway)
    out = tmp_path / "out.csv"
    assert main(["apply", str(cal), str(rec), "-o", str(out)]) == EXIT_TERMINATED
    one_error_line(capsys, "terminated")
    assert list(tmp_path.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_ctrl_c_during_start_up_is_one_line(tmp_path):
    """SIGINT at several moments of start-up (imports of numpy and scipy included): never a traceback."""
    argv = [sys.executable, "-c", "import sys; from compasscal.cli.main import main; sys.exit(main())",
            "field", "--lat", "47", "--lon", "8", "--date", "2026-05-01"]
    outcomes = []
    # the moments are shares of an uninterrupted run's duration, so a loaded machine (slower start-up) still has
    # interrupts landing inside compasscal's start-up rather than all in Python's own
    start = time.monotonic()
    subprocess.run(argv, capture_output=True, timeout=120, check=True)
    whole_s = time.monotonic() - start
    for share in (0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9):
        delay = share * whole_s
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        frames = [line for line in err.splitlines() if line.startswith("  File ")]
        before_handlers = "Traceback" in err and (", in main\n" not in err or (
            frames[-1].endswith(", in main") and "with _Signals(" in err.split(frames[-1])[-1]))
        if "init_import_site" in err or "<frozen site>" in err or before_handlers:
            # Python's own start-up (site, which loads the editable install's finder, named after compasscal), the
            # launcher line still importing compasscal.cli.main, or main()'s first line before its handlers were in
            # place (Python's default handler raised there): a fast start-up makes these moments early
            continue
        assert "Traceback" not in err, (delay, err)
        if proc.returncode == -signal.SIGINT:  # arrived after main() returned, while Python shut down
            assert "total F" in out and not err, (delay, out, err)
            continue
        assert proc.returncode in (0, 130), (delay, proc.returncode, err)
        if proc.returncode == 130:
            assert len(err.strip().splitlines()) == 1 and "interrupted" in err
        outcomes.append(proc.returncode)
    assert 130 in outcomes  # at least one interrupt landed while the command ran


@pytest.mark.parametrize("blocked", ["sim_turn.csv", "sim.plan.toml"])
def test_simulate_vehicle_checks_every_output_before_writing_any(tmp_path, capsys, blocked):
    (tmp_path / blocked).mkdir()  # one of the seven files it would write is a directory
    assert main(["simulate", "--scenario", "vehicle", "-n", "100", "-o", str(tmp_path / "sim.csv")]) == 2
    assert blocked in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == [blocked]  # nothing written


def test_a_signal_before_main_is_inside_its_try_is_held_until_it_is():
    """Between the handlers going in and ``main``'s ``try`` a Ctrl-C is held back, then delivered inside the try.

    Run in a fresh interpreter: a signal mask is per thread, and the test process has other threads (BLAS's) that
    the kernel may hand the signal to, as the command line's process at that point has not."""
    if not hasattr(signal, "pthread_sigmask"):
        pytest.skip("needs POSIX signal masks")
    script = """if True:
        import os, signal, time
        from compasscal.cli.main import _Signals
        with _Signals() as signals:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            print("held", signals.received)
            try:
                signals.release()
                time.sleep(0.05)
            except KeyboardInterrupt:
                print("delivered", signals.received == signal.SIGINT)
    """
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert (done.returncode, done.stdout.split(), done.stderr) == (0, ["held", "None", "delivered", "True"], "")
