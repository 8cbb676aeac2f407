"""The HTTP/websocket contract of compasscal live on a replayed simulation: state, token, save, export, reset."""

from __future__ import annotations

import json
import socket
import time

import pytest
import websockets.sync.client as ws_client
from websockets.exceptions import InvalidStatus

from compasscal.pipeline import run_calibration
from compasscal.data.calibration import Calibration
from compasscal.core.errors import FitRefused
from compasscal.export import export_calibration
from compasscal.live import LineParser, LiveOptions, LiveSession, sources
from compasscal.live.server import PUSH_HZ
from compasscal.simulation import simulate

from _support.live_server import TOKEN, free_udp_port, serve

STATE_FIELDS = {"state", "samples", "coverage_pct", "model", "predicted_heading_error_deg", "missing", "warnings"}


def test_state_grows_to_good_and_matches_calibrate(served_replay):
    status, first = served_replay.request("/api/state")
    assert status == 200 and STATE_FIELDS <= set(first)
    assert first["state"] in ("collecting", "good", "refused")
    good = served_replay.wait_for(lambda s: s["state"] == "good" and s["source"]["finished"]
                                  and s["samples_fitted"] == s["samples"], what="good on every sample")
    assert good["samples"] == 1500 and good["coverage_pct"] >= 90 and good["missing"] == []
    assert good["model"] == "full-accel" and good["predicted_heading_error_deg"] < 1.0
    # "good" is what calibrate accepts on the same samples: the replayed recording, consecutive, with its times
    pred = run_calibration(served_replay.session.source.recording).calibration.quality.prediction
    assert run_calibration(served_replay.session.recording()).calibration.model == good["model"]
    # the same arithmetic on the same rows (the worker's single-threaded BLAS may sum in another order: 1e-9)
    assert good["predicted_heading_error_deg"] == pytest.approx(max(pred.level, pred.tilt30), rel=1e-9)
    assert good["samples_kept"] < good["samples"]  # the picture is thinned, the fit is not


def test_every_request_needs_the_token(served_replay):
    for path, method in (("/", "GET"), ("/api/state", "GET"), ("/api/save", "POST"), ("/static/app.js", "GET"),
                         ("/api/reset", "POST")):
        assert served_replay.request(path, method, token=None)[0] == 401, path
        assert served_replay.request(path, method, token="wrong")[0] == 403, path
    base = served_replay.url.replace("http", "ws") + "/ws"
    for query in ("", "?token=wrong"):
        with pytest.raises(InvalidStatus) as refused:
            ws_client.connect(base + query, open_timeout=5)
        assert refused.value.response.status_code == 403
    status, page = served_replay.request("/")
    assert status == 200 and "compasscal live" in page["text"] and TOKEN in page["text"]


def test_websocket_pushes_at_least_5_hz_with_new_samples(served_replay):
    with ws_client.connect(served_replay.url.replace("http", "ws") + f"/ws?token={TOKEN}", open_timeout=5) as ws:
        cells = json.loads(ws.recv(timeout=5))
        assert cells["type"] == "cells" and len(cells["centres"]) == 100
        times, seqs = [], []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.5:
            msg = json.loads(ws.recv(timeout=5))
            assert msg["type"] == "update" and STATE_FIELDS <= set(msg["state"])
            times.append(time.monotonic())
            seqs.append(msg["points"]["seq"])
    rate = (len(times) - 1) / (times[-1] - times[0])
    assert rate >= 5.0 and rate <= PUSH_HZ * 1.5
    assert seqs == sorted(seqs) and seqs[-1] > seqs[0]  # the replay keeps delivering


def test_save_is_refused_until_good_then_writes_a_loadable_file(replay_factory, tmp_path):
    out = tmp_path / "cal.json"
    session = replay_factory(simulate(1500, motion="sphere", seed=5).recording, 20.0, output=str(out),
                             exporter=export_calibration)
    for served in serve(session):
        status, body = served.request("/api/save", "POST")  # at the start: not good yet
        assert status == 409 and body["saved"] is False and "not good yet" in body["error"]
        assert not out.exists()
        served.wait_for(lambda s: s["state"] == "good", what="good")
        status, body = served.request("/api/save", "POST")
        assert status == 200 and body == {"saved": True, "path": str(out)}
        cal = Calibration.load(out)
        assert cal.model in ("full-accel", "full", "axis") and cal.metadata.get("input_axes") == \
            {"mag": "frd", "accel": "frd"}
        status, body = served.request("/api/export?format=c", "POST")
        assert status == 200 and body["path"].endswith(".h") and "compasscal_apply" in open(body["path"]).read()
        status, body = served.request("/api/export?format=nonsense", "POST")
        assert status == 400 and "unknown export format" in body["error"]
        status, _ = served.request("/api/reset", "POST")
        _, state = served.request("/api/state")
        assert status == 200 and state["samples_kept"] < 200


def test_a_yaw_only_turn_is_never_good(replay_factory):
    rec = simulate(1200, motion="turn", seed=2).recording
    with pytest.raises(FitRefused):
        run_calibration(rec)  # calibrate refuses it ...
    for served in serve(replay_factory(rec, 100.0)):
        end = served.wait_for(lambda s: s["source"]["finished"] and s["refit"]["count"] > 0
                              and s["state"] == "refused", what="refused")
        assert "yaw-only" in end["reason"]  # ... and so does live, with calibrate's reason
        status, body = served.request("/api/save", "POST")
        assert status == 409 and "not good" in body["error"]


def test_impossible_field_strength_is_refused_not_collecting(replay_factory):
    rec = simulate(800, motion="sphere", seed=3, field_strength=5000.0, noise_std=3.0, hard_iron=500.0).recording
    for served in serve(replay_factory(rec, 200.0)):
        state = served.wait_for(lambda s: s["state"] == "refused", what="refused")
        assert "check --units" in state["verdict"]


def test_udp_malformed_lines_and_silence_are_shown_and_recovered(monkeypatch):
    monkeypatch.setattr(sources, "SILENCE_S", 0.5)
    port = free_udp_port()
    rec = simulate(400, motion="sphere", seed=8).recording
    session = LiveSession(lambda sink: sources.UdpSource(sink, f"127.0.0.1:{port}", LineParser(units="uT")),
                          LiveOptions())
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for served in serve(session):
            lines = [",".join(f"{v:.6g}" for v in row) for row in rec.mag[:200]]
            lines[10] = "mx=oops"
            lines[20] = "\x00\x01garbage"
            for k in range(0, 200, 20):
                out.sendto("\n".join(lines[k:k + 20]).encode(), ("127.0.0.1", port))
            state = served.wait_for(lambda s: s["samples"] == 198 and s["source"]["silent"], what="silence")
            assert state["source"]["malformed_lines"] == 2
            assert any("2 malformed line(s)" in w for w in state["warnings"])
            assert any("no data for" in w for w in state["warnings"])
            out.sendto("\n".join(lines[:5]).encode(), ("127.0.0.1", port))  # data return
            # the source reports data before the parser has counted them, and its status line follows after the
            # read (Source._alive, after emit): wait for all three (a loaded CI machine saw the status a read behind)
            state = served.wait_for(lambda s: not s["source"]["silent"] and s["samples"] == 203
                                    and "streaming" in s["source"]["status"], what="recovery")
    finally:
        out.close()
