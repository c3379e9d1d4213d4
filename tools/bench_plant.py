"""Speed of the quadrotor-slung-load plant (sim_bridge.plant.dynamics): real-time factors, measured on one core.

Rows:
* real-time factor of the fixed-step RK4 at 1 kHz physics, driven by ``step(0.001)`` calls
  (lockstep at 1 kHz, one Python call per physics step) and by ``step(0.005)`` calls
  (a 200 Hz controller, five physics steps per call), one-cable Pelican, hover commands
  with a swinging payload;
* the same 1 kHz lockstep including reading ``plant.state`` and a noisy measurement each tick;
* time per physics step inside the compiled loop (one ``step(10 s)`` call), i.e. without
  the Python call overhead, and the part of a ``step(0.001)`` call spent outside it;
* time per right-hand-side evaluation: compiled kernel and numpy reference;
* real-time factor of the reference mode (solve_ivp Radau, rtol 1e-6, atol 1e-8) with a
  200 Hz controller.
"""
from __future__ import annotations

import time

import numpy as np


def _best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(quick: bool = False) -> list[dict]:
    from sim_bridge.plant.dynamics import NX, Plant, reference_rhs, rhs_out

    rows: list[dict] = []
    sim_s = 2.0 if quick else 10.0
    repeats = 2 if quick else 5
    plant = Plant.from_toml()
    rpm = plant.hover_rpm()
    plant.step(0.001, rpm)          # compile / load the cached kernels

    def lockstep(dt):
        n = int(round(sim_s / dt))

        def go():
            plant.reset(payload_relative_velocity=(1.0, 0.0, 0.0))
            step = plant.step
            for _ in range(n):
                step(dt, rpm)
        return go

    t1 = _best_of(lockstep(0.001), repeats)
    rows.append({"name": "plant RK4 1 kHz, step(0.001) calls: real-time factor", "value": sim_s / t1,
                 "unit": "x real time", "note": f"{t1 / sim_s * 1e3:.2f} us per call; goal >= 200"})
    t5 = _best_of(lockstep(0.005), repeats)
    rows.append({"name": "plant RK4 1 kHz, step(0.005) calls (200 Hz ctrl): RTF", "value": sim_s / t5,
                 "unit": "x real time", "note": f"{t5 / sim_s * 1e3 * 5:.2f} us per call"})

    from sim_bridge.plant.payload_noise import PayloadMeasurementNoise
    noise = PayloadMeasurementNoise(seed=0)

    def lockstep_with_reads():
        plant.reset(payload_relative_velocity=(1.0, 0.0, 0.0))
        step, measure = plant.step, noise.measure
        for k in range(int(round(sim_s / 0.001))):
            step(0.001, rpm)
            measure(k * 0.001, plant.state)
    tm = _best_of(lockstep_with_reads, repeats)
    rows.append({"name": "plant RK4 1 kHz step + state + noisy measure: RTF", "value": sim_s / tm,
                 "unit": "x real time", "note": f"{tm / sim_s * 1e3:.2f} us per tick (what a 1 kHz loop pays)"})

    def one_call():
        plant.reset(payload_relative_velocity=(1.0, 0.0, 0.0))
        plant.step(sim_s, rpm)
    tc = _best_of(one_call, repeats)
    per_step_us = tc / (sim_s * 1000) * 1e6
    rows.append({"name": "plant RK4 time per physics step (inside compiled loop)", "value": per_step_us,
                 "unit": "us", "note": f"RTF {sim_s / tc:.0f}x without Python call overhead"})
    rows.append({"name": "plant step(0.001) Python/dispatch overhead per call", "value": t1 / sim_s * 1e3 - per_step_us,
                 "unit": "us", "note": "call cost outside the physics"})

    x, p = plant.state_vector, plant.parameters
    dx = np.zeros(NX)
    n_rhs = 20000 if quick else 200000

    def fast_rhs():
        for _ in range(n_rhs):
            rhs_out(0.0, x, p, rpm, dx)
    tf = _best_of(fast_rhs, 2)
    rows.append({"name": "plant RHS evaluation, compiled (incl. Python call)", "value": tf / n_rhs * 1e6,
                 "unit": "us", "note": "one cable"})
    n_ref = 2000 if quick else 10000

    def ref_rhs():
        for _ in range(n_ref):
            reference_rhs(0.0, x, p, rpm)
    tr = _best_of(ref_rhs, 2)
    rows.append({"name": "plant RHS evaluation, numpy reference", "value": tr / n_ref * 1e6, "unit": "us"})

    ref = Plant.from_toml(integrator="reference")
    ref_s = 0.5 if quick else 2.0

    def reference_run():
        ref.reset(payload_relative_velocity=(1.0, 0.0, 0.0))
        for _ in range(int(round(ref_s / 0.005))):
            ref.step(0.005, rpm)
    trf = _best_of(reference_run, 1)
    rows.append({"name": "plant reference mode (Radau, 200 Hz segments): RTF", "value": ref_s / trf,
                 "unit": "x real time", "note": "solve_ivp restarts each held-input segment"})
    return rows


if __name__ == "__main__":
    for r in run(quick=False):
        print(f"{r['name']:<58} {r['value']:>10.4g} {r['unit']}  {r.get('note', '')}")
