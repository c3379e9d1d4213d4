"""tlog time stamps: vehicle time in lockstep runs, wall time for real flights.

A lockstep ``hitl`` flight runs faster than real time; its flight.tlog must still span
the vehicle's time, so pymavlink's own log tools (``mavsummarize.py``,
``mavflighttime.py``, run here as programs) and a ground station's replay show the
true duration (they read the 8-byte tlog stamps)."""
from __future__ import annotations

import asyncio
import datetime
import re
import subprocess
import sys
import time
from pathlib import Path

from pymavlink import mavutil

from sim_bridge.hitl.command import load_target, run_hitl
from pymavlink_tools import mmss, tool


def test_lockstep_tlog_spans_vehicle_time(tmp_path):
    sc, is_sched = load_target("sim2")
    started = datetime.datetime.now()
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
    summ = subprocess.run(tool("mavsummarize.py") + [str(tlog)], capture_output=True, text=True, timeout=120)
    total = mmss(summ.stdout, r"Total time \(mm:ss\)")
    assert abs(total - span) <= 1.0, summ.stdout
    # UTC base + vehicle time: mavlogdump prints the dates of this run (a late-bound closure once gave 1970)
    dump = subprocess.run(tool("mavlogdump.py") + ["--types", "ATTITUDE", str(tlog)], capture_output=True,
                          text=True, timeout=120)
    lines = [ln for ln in dump.stdout.splitlines() if "ATTITUDE" in ln]
    first, last = (datetime.datetime.strptime(ln.split(": ", 1)[0], "%Y-%m-%d %H:%M:%S.%f")
                   for ln in (lines[0], lines[-1]))
    assert started - datetime.timedelta(seconds=1) < first <= last, (started, lines[0])
    assert abs((last - first).total_seconds() - vehicle_span) < 0.05
    assert f"Log started at about {first:%Y-%m-%d}" in summ.stdout, summ.stdout
    # autonomous time: mavsummarize counts every non-GCS HEARTBEAT, the companion's own
    # (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID = 8) too; the vehicle's alone: OFFBOARD throughout
    auto = subprocess.run(tool("mavsummarize.py") + ["--condition", "HEARTBEAT.autopilot != 8", str(tlog)],
                          capture_output=True, text=True, timeout=120)
    assert mmss(auto.stdout, r"Autonomous time \(mm:ss\)") >= total - 1, auto.stdout
    ft = subprocess.run(tool("mavflighttime.py") + [str(tlog)], capture_output=True, text=True, timeout=120)
    in_air = mmss(ft.stdout, "Total time in air")
    # Simulation 2 flies above 3 m/s (mavflighttime's default threshold) for several seconds
    assert 3 <= in_air <= total, ft.stdout
    # and a lockstep run really is faster than real time here, so wall stamps would be wrong
    print(f"vehicle span {vehicle_span:.1f} s, tlog span {span:.1f} s, run took {wall:.1f} s wall")
