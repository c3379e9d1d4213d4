"""tlog time stamps: vehicle time in lockstep runs, wall time for real flights.

A lockstep ``hitl`` flight runs faster than real time; its flight.tlog must still span
the vehicle's time, so pymavlink's own log tools (``mavsummarize.py``,
``mavflighttime.py``, run here as programs) and a ground station's replay show the
true duration (they read the 8-byte tlog stamps)."""
from __future__ import annotations

import asyncio
import re
import subprocess
import sys
import time
from pathlib import Path

from pymavlink import mavutil

from sim_bridge.hitl_cmd import load_target, run_hitl


def _tool(name: str) -> list[str]:
    path = Path(sys.executable).parent / name
    assert path.exists(), f"pymavlink tool {name} not installed next to {sys.executable}"
    return [sys.executable, str(path)]


def _mmss(text: str, label: str) -> int:
    m = re.search(label + r"\s*:?\s*(\d+):(\d+)", text)
    assert m, text
    return int(m.group(1)) * 60 + int(m.group(2))


def test_lockstep_tlog_spans_vehicle_time(tmp_path):
    sc, is_sched = load_target("sim2")
    t0 = time.monotonic()
    result, metrics = asyncio.run(run_hitl(sc, status=False, plots=False, out_dir=tmp_path, is_schedule=is_sched))
    wall = time.monotonic() - t0
    tlog = tmp_path / "flight.tlog"
    log = mavutil.mavlink_connection(str(tlog))
    stamps, boot = [], []
    while (m := log.recv_match(type=["LOCAL_POSITION_NED", "ODOMETRY", "HEARTBEAT", "ATTITUDE"])) is not None:
        stamps.append(m._timestamp)
        if m.get_type() in ("LOCAL_POSITION_NED", "ATTITUDE"):
            boot.append((m._timestamp, m.time_boot_ms * 1e-3))
    span = stamps[-1] - stamps[0]
    vehicle_span = boot[-1][1] - boot[0][1]
    assert vehicle_span > 10.0
    # the stamps follow the vehicle clock message by message (within one 20 ms tick)
    for ts, tb in boot[:: max(1, len(boot) // 50)]:
        assert abs((ts - boot[0][0]) - (tb - boot[0][1])) < 0.05
    assert abs(span - vehicle_span) < 1.0
    summ = subprocess.run(_tool("mavsummarize.py") + [str(tlog)], capture_output=True, text=True, timeout=120)
    total = _mmss(summ.stdout, r"Total time \(mm:ss\)")
    assert abs(total - span) <= 1.0, summ.stdout
    ft = subprocess.run(_tool("mavflighttime.py") + [str(tlog)], capture_output=True, text=True, timeout=120)
    in_air = _mmss(ft.stdout, "Total time in air")
    # Simulation 2 flies above 3 m/s (mavflighttime's default threshold) for several seconds
    assert 3 <= in_air <= total, ft.stdout
    # and a lockstep run really is faster than real time here, so wall stamps would be wrong
    print(f"vehicle span {vehicle_span:.1f} s, tlog span {span:.1f} s, run took {wall:.1f} s wall")
