"""``compasscal fleet --scheduler``: a real ``dask scheduler`` and ``dask worker`` on 127.0.0.1, started here."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from compasscal.cli.main import main  # noqa: E402
from compasscal.fleet import read_rows  # noqa: E402
from compasscal.simulation.flight import write_flight_csv  # noqa: E402

STARTUP_S = 30.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


def _wait_for_worker(address: str) -> None:
    from distributed import Client

    with Client(address, timeout=f"{STARTUP_S:g}s") as c:
        c.wait_for_workers(1, timeout=STARTUP_S)


def test_fleet_on_a_running_cluster(tmp_path, capsys):
    (tmp_path / "logs" / "uav").mkdir(parents=True)
    for seed in (1, 2):
        write_flight_csv(tmp_path / "logs" / "uav" / f"f{seed}.csv", seed=seed, duration_s=120.0)
    address = f"tcp://127.0.0.1:{_free_port()}"
    dask = [sys.executable, "-m", "dask"]
    procs = []
    try:
        procs.append(subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                                              "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        procs.append(subprocess.Popen(dask + ["worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                              "--nworkers", "1", "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        start = time.monotonic()
        _wait_for_worker(address)
        assert time.monotonic() - start < STARTUP_S
        out = tmp_path / "fleet"
        code = main(["fleet", str(tmp_path / "logs"), "--out", str(out), "--scheduler", address, "--date", "2025.5"])
        assert code == 0, capsys.readouterr().err
        assert "2 logs found, 0 already in the dataset (skipped), 2 calibrated" in capsys.readouterr().out
        rows = read_rows(out)
        assert sorted(r["source"].rsplit("/", 1)[1] for r in rows) == ["f1.csv", "f2.csv"]
        assert all(r["status"] == "ok" and r["vehicle"] == "uav" for r in rows)
        # the cluster outlives the batch: a second run on it with the same options resumes (nothing to do; other
        # options, --date left out, would calibrate again: FleetOptions.fingerprint)
        assert main(["fleet", str(tmp_path / "logs"), "--out", str(out), "--scheduler", address,
                     "--date", "2025.5"]) == 0
        assert "2 already in the dataset (skipped), 0 calibrated" in capsys.readouterr().out
    finally:
        for p in reversed(procs):
            _stop(p)


def test_unreachable_scheduler_is_one_line(tmp_path, capsys):
    write_flight_csv(tmp_path / "f.csv", seed=1, duration_s=60.0)
    code = main(["fleet", str(tmp_path / "f.csv"), "--out", str(tmp_path / "o"), "--scheduler",
                 f"tcp://127.0.0.1:{_free_port()}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "cannot reach the Dask scheduler" in err[0]
