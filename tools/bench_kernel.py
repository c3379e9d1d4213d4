"""Compiled Controller C (companion/control/kernel_c.py) against the Python path: step time and closed loop.

One Controller C step (all stages, 2EI maneuver reference) and closed-loop ``simulate`` of sim2
(Controller C at 100 Hz, plant RK4 at 1 kHz, noise on) with the Python ``GeometricController``
and with ``KernelGeometricController`` (equal outputs: tests/test_control_kernel_c.py). Reported,
never asserted (issue #17's goal: closed loop >= 300x real time on one core).
"""
from __future__ import annotations

import statistics
import time

import numpy as np


def _step_us(controller_cls, n: int) -> float:
    from companion.control.gains import ControllerGains
    from companion.params import VehicleParams
    from companion.schedule import SchedulerOutput
    from companion.shaping import make_shaper
    from companion.trajectory import plan

    veh = VehicleParams.from_toml().replace(gravity_m_s2=9.8)
    ctl = controller_cls(veh, ControllerGains(), variant="C", model_scale=0.9, rate_hz=100.0)
    traj = plan({"position": [0, 0, 0], "velocity": [6, 0, 0]}, {"position": [3, 7, 0], "velocity": [-3, 0, 0]},
                7.0, make_shaper("2ei", veh.swing_period_s))
    refs = [SchedulerOutput(sample=traj.sample(0.01 * k), maneuver_index=1, n_maneuvers=1, maneuvering=True,
                            t_maneuver_s=0.01 * k, new_maneuver=False, trajectory=traj) for k in range(700)]
    rng = np.random.default_rng(0)
    meas = {"quad_position": np.zeros(3), "quad_velocity": np.array([6.0, 0, 0]),
            "quad_quaternion": np.array([0.999, 0.02, -0.03, 0.0]), "quad_body_rate": rng.normal(size=3) * 0.1,
            "payload_position": np.array([0.1, 0.05, 1.2]), "payload_velocity": np.array([6.2, 0.1, 0.0])}
    ctl.update(0.0, meas, refs[0])                         # compile / load the numba cache
    times = []
    for k in range(n):
        t0 = time.perf_counter()
        ctl.update(0.01 * k, meas, refs[k % 700])
        times.append(time.perf_counter() - t0)
    return 1e6 * statistics.median(times)


def _closed_loop(controller_cls, duration_s: float) -> float:
    import companion.control.geometric as geo
    from sim_bridge.scenario import Scenario, simulate

    orig = geo.GeometricController
    geo.GeometricController = controller_cls               # make_controller builds this class
    try:
        sc = Scenario.load("sim2").replace(duration_s=duration_s)
        simulate(sc.replace(duration_s=0.1), "C")
        t0 = time.perf_counter()
        res = simulate(sc, "C")
        return res.metrics["sim_time_s"] / (time.perf_counter() - t0)
    finally:
        geo.GeometricController = orig


def run(quick: bool = False) -> list[dict]:
    from companion.control.geometric import GeometricController
    from companion.control.kernel_c import KernelGeometricController

    n, dur = (2000, 3.0) if quick else (20000, 10.0)
    py, kc = _step_us(GeometricController, n), _step_us(KernelGeometricController, n)
    rows = [{"name": "controller C step, Python stages", "value": py, "unit": "us", "note": "median"},
            {"name": "controller C step, compiled kernel (kernel_c)", "value": kc, "unit": "us",
             "note": f"median; {py / kc:.1f}x faster"}]
    lp, lk = _closed_loop(GeometricController, dur), _closed_loop(KernelGeometricController, dur)
    rows += [{"name": "closed-loop sim2, C at 100 Hz, Python controller", "value": lp, "unit": "x real time",
              "note": "plant RK4 1 kHz, noise on"},
             {"name": "closed-loop sim2, C at 100 Hz, compiled kernel", "value": lk, "unit": "x real time",
              "note": f"{lk / lp:.2f}x the Python controller's; goal >= 300x"}]
    return rows
