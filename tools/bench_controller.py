"""Speed of Controllers A-C: one Controller C step (all stages) and closed-loop ``simulate``.

Reported, never asserted (goals: < 100 us per step, >= 50x real time closed loop, one core).
"""
from __future__ import annotations

import statistics
import time

import numpy as np


def _step_times(n: int) -> list[float]:
    from companion.control.factory import make_controller
    from companion.control.interface import Reference
    from companion.params import VehicleParams
    from companion.shaping import make_shaper
    from companion.trajectory import plan

    veh = VehicleParams.from_toml().replace(gravity_m_s2=9.8)
    ctl = make_controller("C", veh)
    traj = plan({"position": [0, 0, 0], "velocity": [6, 0, 0]}, {"position": [3, 7, 0], "velocity": [-3, 0, 0]},
                7.0, make_shaper("2ei", veh.swing_period_s))
    refs = [traj.sample(0.01 * k) for k in range(700)]
    rng = np.random.default_rng(0)
    meas = {"quad_position": np.zeros(3), "quad_velocity": np.array([6.0, 0, 0]),
            "quad_quaternion": np.array([0.999, 0.02, -0.03, 0.0]), "quad_body_rate": rng.normal(size=3) * 0.1,
            "payload_position": np.array([0.1, 0.05, 1.2]), "payload_velocity": np.array([6.2, 0.1, 0.0])}
    times = []
    for k in range(n):
        ref = Reference.from_sample(refs[k % 700], maneuvering=True)
        t0 = time.perf_counter()
        ctl.update(0.01 * k, meas, ref)
        times.append(time.perf_counter() - t0)
    return times


def run(quick: bool = False) -> list[dict]:
    from sim_bridge.scenario import Scenario, simulate

    rows = []
    times = _step_times(2000 if quick else 20000)
    rows.append({"name": "controller C step (all stages, 2EI maneuver reference)",
                 "value": 1e6 * statistics.median(times), "unit": "us",
                 "note": f"median; p99 {1e6 * sorted(times)[int(0.99 * len(times))]:.1f} us; goal < 100 us"})
    for name, rate, att in (("sim2", 100.0, None), ("sim1", 1000.0, None)):
        sc = Scenario.load(name).replace(controller_rate_hz=rate, attitude_rate_hz=att)
        if quick:
            sc = sc.replace(duration_s=3.0)
        simulate(sc.replace(duration_s=0.1), "C")        # warm caches (numba, hover settling)
        t0 = time.perf_counter()
        res = simulate(sc, "C")
        wall = time.perf_counter() - t0
        rows.append({"name": f"closed-loop {name}, controller C at {rate:g} Hz, plant RK4 1 kHz",
                     "value": res.metrics["sim_time_s"] / wall, "unit": "x real time",
                     "note": f"{res.metrics['sim_time_s']:g} s simulated in {wall:.2f} s; goal >= 50x at 100 Hz"})
    return rows
