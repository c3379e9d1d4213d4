"""`slungload fly` as a separate process against the simulated vehicle over real UDP sockets:
the safety behaviour of issue 6 (link loss, Ctrl-C) and the flight log."""
from __future__ import annotations

import asyncio
import math
import os
import signal
import socket
import sys
import time
from pathlib import Path

import pytest

SCHEDULE = """
name = "short-hop"
[shaper]
kind = "zv"
[[maneuver]]
start_s = 0.5
duration_s = 4.0
position_m = [2.0, 0.0, 0.0]
"""


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


async def _start_fly(tmp_path: Path, port: int, output: str = "setpoint", key_file: Path | None = None):
    sched = tmp_path / "schedule.toml"
    sched.write_text(SCHEDULE)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    extra = ["--signing-key", str(key_file)] if key_file is not None else []
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "companion.cli", "fly", str(sched), "--connect", f"udpin://127.0.0.1:{port}",
        "--output", output, "--log", str(tmp_path / "log"), "--no-plots", "--hold-s", "1.0", *extra,
        stderr=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, env=env)
    return proc


async def _read_until(proc, needle: str, lines: list[str], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            raw = await asyncio.wait_for(proc.stderr.readline(), max(0.01, deadline - time.monotonic()))
        except asyncio.TimeoutError:
            return False
        if not raw:
            return False
        line = raw.decode(errors="replace")
        lines.append(line)
        if needle in line:
            return True
    return False


async def _vehicle(port: int, key: bytes | None = None):
    from sim_bridge.vehicle import SimVehicle, VehicleConfig
    v = SimVehicle(config=VehicleConfig(links=(f"udpout://127.0.0.1:{port}",), speed=1.0, signing_key=key))
    await v.start()
    return v


def test_link_lost_makes_fly_exit_nonzero_quickly(tmp_path):
    """Issue 6 safety: when the vehicle dies mid-flight (its process gone: no more telemetry), `fly`
    stops the schedule, commands HOLD and exits non-zero (3) saying the link was lost, within 1 s."""
    async def main():
        port = _free_udp_port()
        proc = await _start_fly(tmp_path, port)
        vehicle = await _vehicle(port)
        lines: list[str] = []
        try:
            assert await _read_until(proc, "OFFBOARD", lines, 30.0), "".join(lines)
            await asyncio.sleep(1.0)                      # mid-flight
            t_kill = time.monotonic()
            await vehicle.stop()                          # the vehicle is gone: sockets closed, silence
            rc = await asyncio.wait_for(proc.wait(), 10.0)
            t_exit = time.monotonic() - t_kill
            rest = (await proc.stderr.read()).decode(errors="replace")
        finally:
            if proc.returncode is None:
                proc.kill()
            await vehicle.stop()
        return rc, t_exit, "".join(lines) + rest
    rc, t_exit, err = asyncio.run(main())
    print(f"fly exited {t_exit:.3f} s after the vehicle died")
    assert rc == 3, err
    assert "link lost" in err
    # the watchdog's limit is 0.5 s of silence; the whole shutdown is bounded by the 1 s
    assert t_exit < 1.0, f"fly took {t_exit:.2f} s to exit after the vehicle died\n{err}"
    assert (tmp_path / "log" / "history.csv").exists() and (tmp_path / "log" / "metrics.json").exists()


def test_sigint_leaves_vehicle_in_hold(tmp_path):
    """Issue 6 safety: Ctrl-C (SIGINT) mid-flight stops the maneuvers, holds position and leaves OFFBOARD:
    the vehicle ends in HOLD (PX4 AUTO.LOITER), not OFFBOARD, and `fly` exits 130. The link is MAVLink 2
    signed with a key file (a vehicle with the key accepts the companion's frames and nothing else)."""
    import json

    key = bytes(range(32))
    key_file = tmp_path / "signing.key"
    key_file.write_text(key.hex())

    async def main():
        port = _free_udp_port()
        proc = await _start_fly(tmp_path, port, output="attitude", key_file=key_file)
        vehicle = await _vehicle(port, key)
        lines: list[str] = []
        try:
            assert await _read_until(proc, "OFFBOARD", lines, 30.0), "".join(lines)
            await asyncio.sleep(1.5)                      # inside the maneuver
            x_at_sigint = float(vehicle.plant.state.quad_position[0])
            proc.send_signal(signal.SIGINT)
            rc = await asyncio.wait_for(proc.wait(), 10.0)
            rest = (await proc.stderr.read()).decode(errors="replace")
            await asyncio.sleep(0.5)
            mode = vehicle.autopilot.mode
            modes = [m for _, m in vehicle.mode_history]
            x_after = float(vehicle.plant.state.quad_position[0])
            rejected = sum(link.stats.dropped_unsigned for link in vehicle.links)
        finally:
            if proc.returncode is None:
                proc.kill()
            await vehicle.stop()
        return rc, mode, modes, x_at_sigint, x_after, rejected, "".join(lines) + rest
    rc, mode, modes, x0, x1, rejected, err = asyncio.run(main())
    assert rejected == 0
    assert rc == 130, err
    assert "OFFBOARD" in modes
    assert mode == "HOLD", (mode, modes, err)
    # the 2 m hop was interrupted: the vehicle holds near where it was, not at the maneuver's end
    assert x1 < 1.9, (x0, x1)
    metrics = json.loads((tmp_path / "log" / "metrics.json").read_text())
    assert metrics["exit_code"] == 130 and metrics["final_mode"] == "HOLD"
