"""Speed of Controllers A-C: one Controller C step (all stages) and closed-loop ``simulate``.

Rows: one Controller C step through the Python ``GeometricController`` and through the compiled
``KernelGeometricController`` (the default of ``make_controller``; equal outputs:
tests/unit/companion/test_control_kernel_c.py); closed-loop ``simulate`` of sim2 (Controller C at 100 Hz, plant
RK4 at 1 kHz, noise on, 10 s) with the compiled tick loop (``sim_bridge.sim.fast_loop``, the default)
and with the Python loop and Python controller (the path before, same numbers:
tests/unit/sim_bridge/test_fast_loop.py), and sim1 with C at 1 kHz. The closed-loop rows pin this process to one
core and give the best and the median of several repeats with the load average (the figures are
only comparable on an idle machine). Reported, never asserted (goal: >= 300x real time,
stretch 800x; docs/sweep.md).
"""
from __future__ import annotations

import os
import statistics
import time

import numpy as np


def _step_times(n: int, compiled: bool) -> list[float]:
    from companion.control.factory import make_controller
    from companion.control.interface import Reference
    from companion.params import VehicleParams
    from companion.shaping import make_shaper
    from companion.trajectory import plan

    veh = VehicleParams.from_toml().replace(gravity_m_s2=9.8)
    ctl = make_controller("C", veh, compiled=compiled)
    traj = plan({"position": [0, 0, 0], "velocity": [6, 0, 0]}, {"position": [3, 7, 0], "velocity": [-3, 0, 0]},
                7.0, make_shaper("2ei", veh.swing_period_s))
    refs = [Reference.from_sample(traj.sample(0.01 * k), maneuvering=True) for k in range(700)]
    rng = np.random.default_rng(0)
    meas = {"quad_position": np.zeros(3), "quad_velocity": np.array([6.0, 0, 0]),
            "quad_quaternion": np.array([0.999, 0.02, -0.03, 0.0]), "quad_body_rate": rng.normal(size=3) * 0.1,
            "payload_position": np.array([0.1, 0.05, 1.2]), "payload_velocity": np.array([6.2, 0.1, 0.0])}
    ctl.update(0.0, meas, refs[0])                        # compile / load the numba cache
    times = []
    for k in range(n):
        t0 = time.perf_counter()
        ctl.update(0.01 * k, meas, refs[k % 700])
        times.append(time.perf_counter() - t0)
    return times


def _one_core():
    """Pin this process to its first allowed core; returns the previous affinity (None: not supported)."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(before)})
    return before


def closed_loop_rtf(scenario, controller: str = "C", repeats: int = 5, **kw) -> tuple[float, float, float]:
    """(best, median, best per CPU second) real-time factor of ``simulate(scenario, controller, **kw)``
    over ``repeats`` runs. The last divides by this process's CPU time instead of the wall time: on a
    shared machine it approximates what an idle core gives (the wall-time figures count the time the
    other processes hold the core)."""
    from sim_bridge.sim.scenario import simulate

    simulate(scenario.replace(duration_s=0.1), controller, **kw)     # warm caches (numba, hover settling)
    rtf, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = simulate(scenario, controller, **kw)
        t1, c1 = time.perf_counter(), time.process_time()
        rtf.append(res.metrics["sim_time_s"] / (t1 - t0))
        cpu.append(res.metrics["sim_time_s"] / max(c1 - c0, 1e-9))
    return max(rtf), statistics.median(rtf), max(cpu)


def run(quick: bool = False) -> list[dict]:
    from sim_bridge.sim.scenario import Scenario

    rows = []
    n = 2000 if quick else 20000
    for compiled, label in ((False, "Python GeometricController"), (True, "compiled kernel_c (default)")):
        times = _step_times(n, compiled)
        rows.append({"name": f"controller C step, {label}", "value": 1e6 * statistics.median(times), "unit": "us",
                     "note": f"median; p99 {1e6 * sorted(times)[int(0.99 * len(times))]:.1f} us; goal < 100 us"})
    before = _one_core()
    try:
        repeats = 3 if quick else 7
        sim2 = Scenario.load("sim2")
        if quick:
            sim2 = sim2.replace(duration_s=3.0)
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        for label, kw in (("compiled tick loop (default)", {}),
                          ("Python loop + Python controller (before)",
                           {"compiled_loop": False, "controller_options": {"compiled": False}})):
            best, med, cpu = closed_loop_rtf(sim2, "C", repeats, **kw)
            rows.append({"name": f"closed-loop sim2, C at 100 Hz, RK4 1 kHz, noise: {label}", "value": best,
                         "unit": "x real time",
                         "note": f"best of {repeats}, median {med:.0f}x, per CPU second {cpu:.0f}x; one core; "
                                 f"load average {load:.1f}; goal >= 300x (stretch 800x)"})
        sim1 = Scenario.load("sim1").replace(controller_rate_hz=1000.0)
        if quick:
            sim1 = sim1.replace(duration_s=3.0)
        best, med, cpu = closed_loop_rtf(sim1, "C", repeats)
        rows.append({"name": "closed-loop sim1, C at 1000 Hz, RK4 1 kHz, noise (compiled loop)", "value": best,
                     "unit": "x real time",
                     "note": f"best of {repeats}, median {med:.0f}x, per CPU second {cpu:.0f}x; one core"})
    finally:
        if before is not None:
            os.sched_setaffinity(0, before)
    return rows
