"""Control-loop jitter of the companion's fixed-rate task (``companion.mavlink.clocks.RateLoop``).

Runs the asyncio control task in real-time mode at 100 Hz and 250 Hz for a few
seconds each, doing Controller C's full update (eqs. (3.21)-(3.48)) and the
camera estimator's prediction on every tick, as a flight does (without the
MAVLink I/O). Reports the wall-clock wake-up interval deviation from the
nominal period (``jitter``, p50 and p99) and the lateness of the wake-up
relative to its deadline. Measured, never asserted.
"""
from __future__ import annotations

import asyncio

import numpy as np


async def _run_loop(rate_hz: float, seconds: float) -> dict:
    from companion.control.factory import make_controller
    from companion.estimation.camera import CameraPayloadSource
    from companion.mavlink.clocks import RateLoop, RealtimeClock
    from companion.control.interface import Reference
    from companion.params import VehicleParams

    vehicle = VehicleParams.from_toml()
    ctrl = make_controller("C", vehicle, rate_hz=rate_hz)
    src = CameraPayloadSource(vehicle)
    z = np.zeros(3)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    src.camera_sample(0.0, 0.02, -0.01, z, z, q, z)
    ref = Reference.hold(z)
    loop = RateLoop(RealtimeClock(), rate_hz)
    n = int(seconds * rate_hz)
    for _ in range(n):
        t = await loop.tick()
        p, v, _ok = src.measurement(min(t, 0.4), z, z, q, z)
        ctrl.update(t, {"quad_position": z, "quad_velocity": z, "quad_quaternion": q, "quad_body_rate": z,
                        "payload_position": p, "payload_velocity": v}, ref)
    return loop.jitter()


def run(quick: bool = False) -> list[dict]:
    seconds = 1.0 if quick else 4.0
    rows = []
    for rate in (100.0, 250.0):
        j = asyncio.run(_run_loop(rate, seconds))
        note = f"{int(j['ticks'])} ticks in {seconds:g} s real time, Controller C per tick, {int(j['overruns'])} overruns"
        rows.append({"name": f"control loop {rate:g} Hz: |interval - period| p50", "value": j["jitter_p50_ms"],
                     "unit": "ms", "note": note})
        rows.append({"name": f"control loop {rate:g} Hz: |interval - period| p99", "value": j["jitter_p99_ms"],
                     "unit": "ms", "note": note})
        rows.append({"name": f"control loop {rate:g} Hz: wake-up lateness p99", "value": j["lateness_p99_ms"],
                     "unit": "ms", "note": note})
    return rows


if __name__ == "__main__":  # pragma: no cover
    for r in run(quick=False):
        print(f"{r['name']:<50} {r['value']:8.3f} {r['unit']}  ({r['note']})")
