"""Logs at fsspec URLs (an object store, file://), read once per task; a touched log is not calibrated again."""

from __future__ import annotations

import os

import pytest

pytest.importorskip("distributed")
pytest.importorskip("fsspec")

from compasscal.core.errors import InputError  # noqa: E402
from compasscal.fleet import FleetOptions, discover, open_client, read_rows, run_fleet  # noqa: E402
from compasscal.fleet.dataset import row_calibration_path  # noqa: E402
from compasscal.fleet.storage import find, folder_of, local_file, name_of  # noqa: E402
from compasscal.simulation.flight import write_flight_csv  # noqa: E402

SIM_S = 120.0


@pytest.fixture(scope="module")
def client():
    c = open_client(workers=1, processes=False)  # in-process: the memory:// filesystem is this process's
    yield c
    c.close()
    c.cluster.close()


@pytest.fixture
def bucket(tmp_path):
    """A memory:// 'object store' with two vehicles' logs and a corrupt one."""
    import fsspec

    fs = fsspec.filesystem("memory")
    root = f"/fleet-{os.getpid()}-{tmp_path.name}"
    write_flight_csv(tmp_path / "a.csv", seed=1, duration_s=SIM_S)
    write_flight_csv(tmp_path / "b.csv", seed=2, duration_s=SIM_S)
    fs.pipe({f"{root}/uav-a/flight.csv": (tmp_path / "a.csv").read_bytes(),
             f"{root}/uav-b/flight.csv": (tmp_path / "b.csv").read_bytes(),
             f"{root}/uav-b/corrupt.bin": b"\xa3\x95 not a dataflash log" * 40,
             f"{root}/uav-b/notes.txt": b"not a log"})
    yield f"memory://{root}"
    fs.rm(root, recursive=True)


def test_find_names_and_local_copies(bucket, tmp_path):
    found = find(bucket, (".csv", ".bin"))
    assert list(found) == [f"{bucket}/uav-a/flight.csv", f"{bucket}/uav-b/corrupt.bin", f"{bucket}/uav-b/flight.csv"]
    assert all(size and size > 0 for size, _ in found.values())  # the listing brings the sizes
    assert discover(f"{bucket}/**/*.bin") == [f"{bucket}/uav-b/corrupt.bin"]
    url = f"{bucket}/uav-b/corrupt.bin"
    assert (name_of(url), folder_of(url)) == ("corrupt.bin", "uav-b")
    with local_file(url) as local:
        assert local != url and local.endswith("/corrupt.bin") and open(local, "rb").read(2) == b"\xa3\x95"
    assert not os.path.exists(local)  # the copy is gone afterwards
    plain = tmp_path / "x.csv"
    plain.write_text("t\n")
    with local_file(str(plain)) as local:
        assert local == str(plain)  # a local path is used as it is
    with pytest.raises(InputError, match="no such folder, file or glob"):
        find(f"{bucket}/missing", (".csv",))
    with pytest.raises(InputError, match="nosuchprotocol"):
        find("nosuchprotocol://bucket/logs", (".csv",))


def test_batch_from_urls_and_resume(client, bucket, tmp_path):
    out = tmp_path / "fleet"
    opts = FleetOptions(job="flight", date=2025.5)
    run = run_fleet([bucket], str(out), opts, client=client)
    assert (run.found, run.run, run.failed_logs) == (3, 3, 1)
    rows = {r["source"]: r for r in read_rows(out)}
    ok = rows[f"{bucket}/uav-a/flight.csv"]
    assert ok["status"] == "ok" and ok["vehicle"] == "uav-a" and ok["size_bytes"] > 0
    bad = rows[f"{bucket}/uav-b/corrupt.bin"]
    # the message names the URL, never the worker's temporary copy
    assert bad["status"] == "error" and "compasscal-fleet-" not in bad["message"] and bad["vehicle"] == "uav-b"
    text = row_calibration_path(out, ok).read_text()
    assert "compasscal-fleet-" not in text
    again = run_fleet([bucket], str(out), opts, client=client)
    assert (again.skipped, again.run, again.rows) == (3, 0, 0)


def test_a_touched_log_is_hashed_again_but_not_calibrated_again(client, tmp_path):
    logs = tmp_path / "logs" / "uav-a"
    logs.mkdir(parents=True)
    csv, _ = write_flight_csv(logs / "flight.csv", seed=4, duration_s=SIM_S)
    out = tmp_path / "fleet"
    opts = FleetOptions(job="flight", date=2025.5)
    first = run_fleet([str(logs)], str(out), opts, client=client)
    assert (first.run, first.ok) == (1, 1)
    os.utime(csv, ns=(csv.stat().st_atime_ns, csv.stat().st_mtime_ns + 10**9))  # same content, new time
    second = run_fleet([f"file://{logs}"], str(out), opts, client=client)  # and named by a file:// URL
    assert (second.skipped, second.run, second.rows) == (1, 0, 0)
    assert len(read_rows(out)) == 1
