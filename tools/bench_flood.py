"""Responsiveness of the simulated vehicle under a MAVLink flood (measured, never asserted).

``slungload serve`` runs in its own process on a udpin port. A second process
floods that port with valid MAVLink 2 frames the vehicle parses and ignores
(LOCAL_POSITION_NED, ODOMETRY, ATTITUDE from another system), as fast as one
Python process can send. Meanwhile this process sends a PING every 50 ms from its
own socket and counts the answers (and their round-trip time), before, during and
after the flood; the vehicle's resident memory (``/proc/PID/status`` VmRSS) is
sampled throughout. The transport's flood control (``companion.mavlink.transport``:
priority for PING and commands, a bounded per-sender backlog decoded under a
budget per loop iteration) is what is measured.
"""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import numpy as np

FLOOD_CODE = r"""
import socket, sys, time
from pymavlink.dialects.v20 import common as m
port, seconds, rate = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
enc = m.MAVLink(None, srcSystem=77, srcComponent=1)
frames = []
for k in range(256):
    msgs = (enc.local_position_ned_encode(k, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3),
            enc.odometry_encode(k, 1, 12, 1, 2, -3, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [float('nan')] * 21,
                                [float('nan')] * 21),
            enc.attitude_encode(k, 0.1, 0.2, 0.3, 0, 0, 0))
    for msg in msgs:
        frames.append(bytes(msg.pack(enc)))
        enc.seq = (enc.seq + 1) % 256
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setblocking(False)
addr = ("127.0.0.1", port)
n = sent = 0
t0 = time.perf_counter()
end = t0 + seconds
L = len(frames)
while True:
    now = time.perf_counter()
    if now >= end:
        break
    due = int((now - t0) * rate) if rate > 0 else n + 1000   # paced (rate > 0) or as fast as possible
    while n < due:
        try:
            s.sendto(frames[n % L], addr)
            sent += 1
        except (BlockingIOError, OSError):
            pass
        n += 1
        if n % 1000 == 0 and time.perf_counter() >= end:
            break
print(sent / seconds)
"""


#: Flood rates [msg/s]: paced, and 0 = as fast as one Python process can send.
FLOOD_RATES = (100_000.0, 0.0)


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def _phase(sock, enc, seconds: float, pid: int, seq0: int):
    """PING every 50 ms for ``seconds``; returns (sent, answered, rtts_ms, rss samples, next seq)."""
    from pymavlink.dialects.v20 import common as mavlink2
    dec = mavlink2.MAVLink(None)
    sent_at: dict[int, float] = {}
    rtts, rss = [], []
    seq = seq0
    end = time.perf_counter() + seconds
    next_ping = time.perf_counter()
    while True:
        now = time.perf_counter()
        if now >= end + 0.3:        # 0.3 s grace for the last answers
            break
        if now >= next_ping and now < end:
            sock.send(bytes(enc.ping_encode(int(now * 1e6), seq, 0, 0).pack(enc)))
            sent_at[seq] = now
            seq += 1
            next_ping += 0.05
            rss.append(_rss_mb(pid))
        try:
            data = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            time.sleep(0.001)
            continue
        for m in dec.parse_buffer(data) or []:
            if m.get_type() == "PING" and m.target_system == 255 and m.seq in sent_at:
                rtts.append((time.perf_counter() - sent_at.pop(m.seq)) * 1e3)
    n_sent = seq - seq0
    return n_sent, len(rtts), rtts, rss, seq


def run(quick: bool = False) -> list[dict]:
    from pymavlink.dialects.v20 import common as mavlink2

    flood_s = 1.5 if quick else 3.0
    calm_s = 1.0 if quick else 2.0
    port = _free_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    vehicle = subprocess.Popen([sys.executable, "-m", "companion.cli", "serve", "--listen",
                                f"udpin://127.0.0.1:{port}", "--status-interval", "0"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    rows = []
    try:
        deadline = time.time() + 30
        while time.time() < deadline:           # wait until it is up
            line = vehicle.stdout.readline()
            if "Ctrl-C" in line or not line:
                break
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.connect(("127.0.0.1", port))
        sock.setblocking(False)
        enc = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        pid = vehicle.pid
        seq = 0
        pct = (lambda a: float(np.percentile(a, 99)) if a else float("nan"))
        med = (lambda a: float(np.median(a)) if a else float("nan"))
        sent0, ans0, rtt0, rss0, seq = _phase(sock, enc, calm_s, pid, seq)
        rows.append({"name": "flood: vehicle RSS before any flood", "value": float(np.nanmedian(rss0)),
                     "unit": "MB", "note": f"PINGs answered {ans0}/{sent0}, round trip p50 {med(rtt0):.2f} ms"})
        for target in FLOOD_RATES:
            flooder = subprocess.Popen([sys.executable, "-c", FLOOD_CODE, str(port), str(flood_s), str(target)],
                                       stdout=subprocess.PIPE, text=True)
            time.sleep(0.2)                       # flood under way
            sent1, ans1, rtt1, rss1, seq = _phase(sock, enc, flood_s - 0.4, pid, seq)
            rate = float(flooder.communicate(timeout=60)[0].strip() or "nan")
            time.sleep(0.5)
            sent2, ans2, rtt2, rss2, seq = _phase(sock, enc, calm_s, pid, seq)
            label = f"{target / 1e3:.0f}k/s" if target > 0 else "max"
            note = f"flood {label}: {rate / 1e3:.0f} k msg/s achieved for {flood_s:g} s; PING every 50 ms"
            rows += [
                {"name": f"flood {label}: PINGs answered during flood", "value": ans1 / max(sent1, 1),
                 "unit": "fraction", "note": f"{ans1}/{sent1} (after: {ans2}/{sent2}); {note}"},
                {"name": f"flood {label}: PING round trip p50 / p99", "value": med(rtt1), "unit": "ms",
                 "note": f"p99 {pct(rtt1):.1f} ms"},
                {"name": f"flood {label}: vehicle RSS peak during / after", "value": float(np.nanmax(rss1)),
                 "unit": "MB", "note": f"after: {float(np.nanmedian(rss2)):.1f} MB (0.5-{0.5 + calm_s:g} s later)"},
            ]
        sock.close()
    finally:
        vehicle.terminate()
        try:
            vehicle.wait(timeout=10)
        except subprocess.TimeoutExpired:
            vehicle.kill()
    return rows


if __name__ == "__main__":  # pragma: no cover
    for r in run(quick="--quick" in sys.argv):
        print(f"{r['name']:<50} {r['value']:10.3f} {r['unit']}  ({r.get('note', '')})")
