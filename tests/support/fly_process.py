"""`slungload fly` as a child process and an emulated vehicle beside it, for the tests that fly them over UDP."""
from __future__ import annotations

import asyncio
import os
import sys
import time
from pathlib import Path

from ports import bound_port
from schedules import hop

#: the 2 m short hop the fly-process tests fly
SCHEDULE = hop(north_m=2.0, duration_s=4.0, name="short-hop")


_WARM: list[bool] = []


def warm_vehicle() -> None:
    """Build and step one throwaway SimVehicle in this process, once: the vehicle module's import, the plant's
    compiled kernels (loaded from numba's disk cache) and the hover settling of its first construction.

    Call it before starting a `fly` that waits for the vehicle this process builds next. `fly` waits 10 s of
    wall time for the vehicle's first heartbeat; at load 17 on the 2 cores a worker's first vehicle took 52 s of
    wall time to import and build (1.7 CPU-s, the process got ~3 % of a core), a second one 15 s (0.57 CPU-s),
    and `fly` gave up ("no vehicle heartbeat ... within 10 s", exit 1) before the vehicle had started."""
    if _WARM:
        return
    from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig
    SimVehicle(config=VehicleConfig(links=(), start="air", lockstep=True)).step()
    _WARM.append(True)


async def start_fly(run_dir: Path, output: str = "setpoint", key_file: Path | None = None,
                     args: tuple[str, ...] = ()):
    """Start `slungload fly` listening on a port it binds itself (port 0); returns (process, port, lines).
    The vehicle this process builds next is warmed first (:func:`warm_vehicle`)."""
    warm_vehicle()
    sched = run_dir / "schedule.toml"
    sched.write_text(SCHEDULE)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    extra = (["--signing-key", str(key_file)] if key_file is not None else []) + list(args)
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "companion.cli", "fly", str(sched), "--connect", "udpin://127.0.0.1:0",
        "--output", output, "--log", str(run_dir / "log"), "--no-plots", "--hold-s", "1.0", *extra,
        stderr=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, env=env)
    lines: list[str] = []
    assert await read_until(proc, "[local ", lines, 30.0), "".join(lines)
    port = bound_port(lines[-1])
    assert port, lines[-1]
    return proc, port, lines


async def read_until(proc, needle: str, lines: list[str], timeout_s: float) -> bool:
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


#: a free-running vehicle at 4x real time takes PX4's default COM_OF_LOSS_T (1 s) as 0.25 s of wall time: a
#: companion stalled that long by a loaded machine (fresh-clone run: 459 overruns, p99 31 ms, one stall
#: longer) trips the offboard-loss failsafe, which is not what these tests judge; 4 s = 1 s of wall time,
#: as the real-PX4 MAVSDK tests' 3 s at speed 4 (tests/interop/test_real_px4_mavsdk.py)
LOADED_MACHINE_PARAMS = {"COM_OF_LOSS_T": 4.0}


async def start_vehicle(port: int, key: bytes | None = None, **config):
    from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig
    config.setdefault("speed", 1.0)
    config.setdefault("start", "air")       # the thesis's flights start from a hover (serve boots on the ground)
    v = SimVehicle(config=VehicleConfig(links=(f"udpout://127.0.0.1:{port}",), signing_key=key, **config))
    await v.start()
    return v
