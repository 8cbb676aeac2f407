"""Benchmark of ``compasscal live``: input rate sustained, page update rate, new-sample latency, CPU and memory.

Runs ``compasscal live`` as a separate process (so its CPU and memory are its own) on loopback only:

1. UDP at 1000 samples/s (a simulated hand-held rotation, 10 lines per datagram every 10 ms) for ``--seconds``;
   a websocket client plays the page and records when each sample is first shown (latency) and how often updates
   arrive.
2. A long recording (``--replay-minutes`` of a 100 Hz simulation, default one hour) replayed with ``--speed`` so
   that it streams several thousand samples/s: CPU and memory per window must stay flat.

Prints a table per phase and a summary; ``python benchmarks/bench_live.py [--seconds 40] [--replay-minutes 60]``.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import websockets.sync.client as ws_client

from compasscal.io import write_table
from compasscal.simulation import simulate

CLI = [sys.executable, "-m", "compasscal.cli.main", "live"]
TICK = os.sysconf("SC_CLK_TCK")
WINDOW_S = 5.0


def _one(pid: int) -> tuple[float, float, int]:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    with open(f"/proc/{pid}/status") as f:
        rss = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024
    return (int(fields[11]) + int(fields[12])) / TICK, rss, int(fields[1])


def proc_usage(pid: int) -> tuple[float, float]:
    """(CPU seconds used so far, resident memory in MiB) of a process and its children (the refit worker), from
    /proc."""
    cpu, rss, _ = _one(pid)
    for entry in os.listdir("/proc"):
        if entry.isdigit() and int(entry) != pid:
            try:
                c, r, parent = _one(int(entry))
            except (OSError, StopIteration, IndexError):
                continue  # gone meanwhile, or a kernel thread
            if parent == pid:
                cpu, rss = cpu + c, rss + r
    return cpu, rss


def start_live(args: list[str]) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(CLI + args + ["--port", "0", "--no-browser", "--token", "bench"], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, text=True)
    line = proc.stdout.readline()
    if not line.startswith("compasscal live: http://"):
        proc.kill()
        raise SystemExit(f"compasscal live did not start: {line!r}")
    threading.Thread(target=proc.stdout.read, daemon=True).start()  # drain the status lines
    return proc, line.split(": ", 1)[1].strip()


class PageClient(threading.Thread):
    """A websocket client that records (arrival time, samples shown so far, state) of every update."""

    def __init__(self, url: str):
        super().__init__(daemon=True)
        self.url = url.replace("http://", "ws://").replace("/?token=", "/ws?token=")
        self.updates: list[tuple[float, int, str]] = []
        self.stop = threading.Event()

    def run(self) -> None:
        with ws_client.connect(self.url, open_timeout=10, max_size=None) as ws:
            while not self.stop.is_set():
                try:
                    msg = json.loads(ws.recv(timeout=1.0))
                except TimeoutError:
                    continue
                if msg.get("type") == "update":
                    self.updates.append((time.monotonic(), msg["points"]["seq"], msg["state"]["state"]))


def windows(pid: int, t0: float, seconds: float, marks: list) -> None:
    """Sample CPU and memory every WINDOW_S into ``marks`` until ``seconds`` have passed."""
    last_cpu, _ = proc_usage(pid)
    last_t = time.monotonic()
    while time.monotonic() - t0 < seconds:
        time.sleep(WINDOW_S)
        cpu, rss = proc_usage(pid)
        now = time.monotonic()
        marks.append((now - t0, 100 * (cpu - last_cpu) / (now - last_t), rss))
        last_cpu, last_t = cpu, now


def phase_udp(seconds: float, rate_hz: float = 1000.0) -> dict:
    n = int(seconds * rate_hz)
    rec = simulate(n, motion="sphere", duration_s=max(seconds, 60.0), noise_std=0.3, seed=1).recording
    table = np.column_stack([rec.mag, rec.accel_mps2, rec.gyro_rad_s])
    lines = [",".join(f"{v:.5g}" for v in row).encode() for row in table]
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    udp_port = probe.getsockname()[1]
    probe.close()
    proc, url = start_live(["--source", f"udp:127.0.0.1:{udp_port}", "--units", "uT", "--accel-units", "mps2"])
    client = PageClient(url)
    client.start()
    time.sleep(1.0)
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent_at = np.zeros(n)
    marks: list = []
    t0 = time.monotonic()
    sampler = threading.Thread(target=windows, args=(proc.pid, t0, seconds, marks), daemon=True)
    sampler.start()
    per = 10
    for k in range(0, n, per):  # 10 lines every 10 ms = 1000 samples/s
        due = t0 + k / rate_hz
        pause = due - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        now = time.monotonic()
        out.sendto(b"\n".join(lines[k:k + per]) + b"\n", ("127.0.0.1", udp_port))
        sent_at[k:k + per] = now
    send_span = time.monotonic() - t0
    time.sleep(1.0)
    sampler.join(WINDOW_S + 1)
    client.stop.set()
    client.join(3)
    proc.send_signal(2)
    proc.wait(5)
    up = [u for u in client.updates if u[0] >= t0]
    times = np.array([u[0] for u in up])
    seqs = np.array([u[1] for u in up])
    latency = []
    shown = 0
    for t, s in zip(times, seqs):  # every sample is first shown by the first update that counts it
        if s > shown:
            latency.append(t - sent_at[shown:min(s, n)])
            shown = s
    latency = np.concatenate(latency) * 1000 if latency else np.array([np.nan])
    during = (times >= t0 + 1) & (times <= t0 + send_span)
    gaps = np.diff(times[during])
    return {"sent_rate": n / send_span, "received": int(seqs.max()) if seqs.size else 0, "n": n,
            "update_hz": 1 / np.median(gaps) if gaps.size else float("nan"),
            "update_gap_max_ms": 1000 * gaps.max() if gaps.size else float("nan"),
            "latency_median_ms": float(np.median(latency)), "latency_p99_ms": float(np.percentile(latency, 99)),
            "latency_max_ms": float(np.max(latency)), "marks": marks,
            "final_state": up[-1][2] if up else "none"}


def phase_replay(minutes: float, speed: float) -> dict:
    n = int(minutes * 60 * 100)
    rec = simulate(n, motion="sphere", duration_s=minutes * 60, noise_std=0.3, seed=2).recording
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "long.csv"
        write_table(path, {"t": rec.t_s, "mx_uT": rec.mag[:, 0], "my_uT": rec.mag[:, 1], "mz_uT": rec.mag[:, 2],
                           "ax": rec.accel_mps2[:, 0], "ay": rec.accel_mps2[:, 1], "az": rec.accel_mps2[:, 2],
                           "gx": rec.gyro_rad_s[:, 0], "gy": rec.gyro_rad_s[:, 1], "gz": rec.gyro_rad_s[:, 2]})
        proc, url = start_live(["--source", f"replay:{path}", "--speed", str(speed)])
        client = PageClient(url)
        client.start()
        marks: list = []
        t0 = time.monotonic()
        seconds = minutes * 60 / speed
        windows(proc.pid, t0, seconds, marks)
        time.sleep(1.5)  # the last samples reach the page
        client.stop.set()
        client.join(3)
        proc.send_signal(2)
        proc.wait(5)
    seqs = [u[1] for u in client.updates]
    return {"n": n, "received": max(seqs) if seqs else 0, "rate": n / seconds, "marks": marks,
            "final_state": client.updates[-1][2] if client.updates else "none"}


def table(marks: list) -> str:
    rows = ["| t (s) | CPU (% of one core, with the refit worker) | RSS (MiB, with the worker) |", "|---|---|---|"]
    rows += [f"| {t:.0f} | {cpu:.0f} | {rss:.1f} |" for t, cpu, rss in marks]
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=40.0, help="UDP phase length at 1000 samples/s")
    parser.add_argument("--replay-minutes", type=float, default=60.0, help="length of the replayed recording")
    parser.add_argument("--speed", type=float, default=60.0, help="replay speed (60: one hour in one minute)")
    args = parser.parse_args()

    # this process plays the sensor and the page: its own garbage collection must not delay the time stamps
    gc.disable()
    udp = phase_udp(args.seconds)
    print(f"## UDP input at 1000 samples/s for {args.seconds:g} s\n")
    print("| figure | measured | target |\n|---|---|---|")
    print(f"| input rate sent / samples taken | {udp['sent_rate']:.0f}/s, {udp['received']} of {udp['n']} | "
          "1000/s, all |")
    print(f"| page update rate (median) | {udp['update_hz']:.1f} Hz (longest gap {udp['update_gap_max_ms']:.0f} ms) "
          "| >= 5 Hz |")
    print(f"| new-sample latency median / p99 / max | {udp['latency_median_ms']:.0f} / {udp['latency_p99_ms']:.0f} / "
          f"{udp['latency_max_ms']:.0f} ms | <= 200 ms |")
    print(f"| state at the end | {udp['final_state']} | good |\n")
    print(table(udp["marks"]) + "\n")
    rep = phase_replay(args.replay_minutes, args.speed)
    print(f"## Replay of {args.replay_minutes:g} min at 100 Hz ({rep['n']} samples) at x{args.speed:g} "
          f"({rep['rate']:.0f} samples/s)\n")
    print(f"samples taken {rep['received']} of {rep['n']}; state at the end: {rep['final_state']}\n")
    print(table(rep["marks"]))
    rss = [m[2] for m in rep["marks"]]
    cpu = [m[1] for m in rep["marks"]]
    if rss:
        print(f"\nmemory first / last window: {rss[0]:.1f} / {rss[-1]:.1f} MiB; CPU first / last window: "
              f"{cpu[0]:.0f} / {cpu[-1]:.0f} %")


if __name__ == "__main__":
    main()
