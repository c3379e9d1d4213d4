"""Control-loop jitter of the companion's fixed-rate task (``companion.mavlink.clocks.RateLoop``), under load.

Runs the asyncio control task in real-time mode at 100 Hz and 250 Hz, doing
Controller C's full update (eqs. (3.21)-(3.48)) and the camera estimator's
prediction on every tick, as a flight does (without the MAVLink I/O), while a
CPU hog (a bounded busy-loop subprocess started and ended here, one per core but
ours) keeps the machine's other core busy. Three schedulings are measured one
after another in the same conditions:

* ``sleep``: asyncio sleep to the deadline (the RateLoop before deadline scheduling);
* ``spin``: sleep to ``spin_s`` before the deadline, then spin to it (``RealtimeClock`` default);
* ``spin+fifo``: the same with ``request_realtime_priority()`` (SCHED_FIFO) where permitted.

Reports p50/p99 of the wall-clock |interval - period| and the wake-up lateness.
Measured, never asserted.
"""
from __future__ import annotations

import asyncio
import os
import subprocess
import sys

import numpy as np

_HOG = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass\n"


def start_hogs(seconds: float, n: int | None = None) -> list[subprocess.Popen]:
    """``n`` (default: every core but one, at least one, at most 3) busy-loop processes, each ending
    by itself after ``seconds``; stop them early with :func:`stop_hogs`."""
    if n is None:
        n = min(3, max(1, (os.cpu_count() or 2) - 1))
    return [subprocess.Popen([sys.executable, "-c", _HOG.format(s=float(seconds))]) for _ in range(n)]


def stop_hogs(hogs: list[subprocess.Popen]) -> None:
    for p in hogs:
        if p.poll() is None:
            p.kill()
        p.wait()


async def _run_loop(rate_hz: float, seconds: float, spin_s: float) -> dict:
    from companion.control.factory import make_controller
    from companion.control.interface import Reference
    from companion.estimation.camera import CameraPayloadSource
    from companion.mavlink.clocks import RateLoop, RealtimeClock
    from companion.params import VehicleParams

    vehicle = VehicleParams.from_toml()
    ctrl = make_controller("C", vehicle, rate_hz=rate_hz)
    src = CameraPayloadSource(vehicle)
    z = np.zeros(3)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    src.camera_sample(0.0, 0.02, -0.01, z, z, q, z)
    ref = Reference.hold(z)
    loop = RateLoop(RealtimeClock(spin_s=spin_s), rate_hz)
    n = int(seconds * rate_hz)
    for _ in range(n):
        t = await loop.tick()
        p, v, _ok = src.measurement(min(t, 0.4), z, z, q, z)
        ctrl.update(t, {"quad_position": z, "quad_velocity": z, "quad_quaternion": q, "quad_body_rate": z,
                        "payload_position": p, "payload_velocity": v}, ref)
    return loop.jitter()


def _measure(rate: float, seconds: float, mode: str) -> tuple[dict, str]:
    from companion.mavlink.clocks import RealtimeClock, request_realtime_priority
    spin = 0.0 if mode == "sleep" else RealtimeClock.SPIN_S
    prio = "SCHED_OTHER"
    if mode == "spin+fifo":
        prio = request_realtime_priority()
    try:
        return asyncio.run(_run_loop(rate, seconds, spin)), prio
    finally:
        if mode == "spin+fifo" and hasattr(os, "sched_setscheduler"):
            try:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass


def run(quick: bool = False) -> list[dict]:
    seconds = 1.0 if quick else 4.0
    modes = ("sleep", "spin", "spin+fifo")
    rates = (100.0, 250.0)
    hogs = start_hogs(seconds * len(modes) * len(rates) + 10.0)
    rows = []
    try:
        for rate in rates:
            for mode in modes:
                j, prio = _measure(rate, seconds, mode)
                note = (f"{int(j['ticks'])} ticks in {seconds:g} s, Controller C per tick, {len(hogs)} CPU hog(s), "
                        f"{prio}, {int(j['overruns'])} overruns")
                for key, what in (("jitter_p50_ms", "|interval - period| p50"),
                                  ("jitter_p99_ms", "|interval - period| p99"),
                                  ("lateness_p99_ms", "wake-up lateness p99")):
                    rows.append({"name": f"control loop {rate:g} Hz {mode}: {what}", "value": j[key],
                                 "unit": "ms", "note": note})
    finally:
        stop_hogs(hogs)
    return rows


if __name__ == "__main__":  # pragma: no cover
    for r in run(quick="--quick" in sys.argv):
        print(f"{r['name']:<56} {r['value']:8.3f} {r['unit']}  ({r['note']})")
