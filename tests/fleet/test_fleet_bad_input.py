"""Bad input to ``compasscal fleet`` (issue 22): a corrupt results part, options that would fail every log, and a
batch in which no log could be processed; one line, exit 2 or 3."""

from __future__ import annotations

import pytest

pytest.importorskip("distributed")
pyarrow = pytest.importorskip("pyarrow")

import pyarrow.parquet as pq  # noqa: E402

import compasscal.cli.fleet as fleet_cli  # noqa: E402
from compasscal.cli.main import main  # noqa: E402
from compasscal.core.errors import InputError  # noqa: E402
from compasscal.fleet import open_client, read_rows  # noqa: E402
from compasscal.fleet.dataset import RESULTS, write_part  # noqa: E402


def one_line(capsys, *words) -> str:
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith(("fleet", "dash"))]
    assert len(err) == 1 and "Traceback" not in err[0], err
    for word in words:
        assert word in err[0], err
    return err[0]


@pytest.fixture
def dataset(tmp_path):
    out = tmp_path / "fleet"
    write_part(out, [{"source": "a.bin", "sha256": "ab" * 32, "job": "flight", "status": "error", "message": "x",
                      "instance": 0, "run_at": "2026-01-01T00:00:00"}])
    return out


@pytest.mark.parametrize("content", [b"garbage", b"PAR1" + b"\x00" * 64, None])
def test_corrupt_part_is_named_with_the_fix(dataset, content, capsys):
    bad = dataset / RESULTS / "part-zz.parquet"
    if content is None:  # valid Parquet, another schema
        pq.write_table(pyarrow.table({"other": [1, 2]}), bad)
    else:
        bad.write_bytes(content)
    with pytest.raises(InputError, match="move it out of"):
        read_rows(dataset)
    assert main(["fleet", "--report", str(dataset)]) == 2
    line = one_line(capsys, "part-zz.parquet", "move it out of")
    assert len(line) < 400


def test_good_parts_still_read(dataset):
    assert [r["source"] for r in read_rows(dataset)] == ["a.bin"]


@pytest.mark.parametrize("extra,named", [(["--max-heading-error", "-1"], "--max-heading-error -1"),
                                         (["--max-heading-error", "nan"], "--max-heading-error nan"),
                                         (["--date", "1800-01-01"], "--date 1800-01-01"),
                                         (["--date", "2040-01-01", "--field-model", "wmm2025"], "WMM2025")])
def test_options_that_fail_every_log_are_refused_before_a_cluster(extra, named, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(fleet_cli, "open_client", lambda **kw: pytest.fail("a cluster was started"))
    (tmp_path / "a.csv").write_text("t,mx,my,mz\n0,1,2,3\n")
    assert main(["fleet", str(tmp_path / "a.csv"), "--out", str(tmp_path / "out")] + extra) == 2
    one_line(capsys, named)


def test_a_batch_with_no_log_processed_exits_3(tmp_path, capsys, monkeypatch):
    client = open_client(workers=1, processes=False)
    monkeypatch.setattr(fleet_cli, "open_client", lambda **kw: client)
    logs = tmp_path / "logs"
    logs.mkdir()
    for i, name in enumerate(("a.bin", "b.bin")):  # different bytes: identical logs are calibrated once
        (logs / name).write_bytes(b"\xa3\x95 not a dataflash log" * (40 + i))
    assert main(["fleet", str(logs), "--out", str(tmp_path / "out")]) == 3
    # an in-process worker's own chatter (pymavlink's "Skipped bad bytes") shares this stderr: the error is the last
    err = capsys.readouterr().err.strip().splitlines()
    assert [line for line in err if "error:" in line] == err[-1:], err
    assert "none of the 2 logs could be processed" in err[-1] and "DataFlash" in err[-1], err
    assert len(read_rows(tmp_path / "out")) == 2  # the failure rows are kept
