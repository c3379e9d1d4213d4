"""Speed of the model predictive Controllers D/E (thesis ch. 4): QP solve and whole step.

Flies Sims 5 and 6 (sec. 4.3) in closed loop with Controller D on the sec. 3.2
plant, pinned to one core, and times (a) OSQP's ``solve()`` (12 variables, 24
constraints: 3 moves x 4 motor thrusts, bounds and rate bounds) and (b) the
whole ``MPCController.update`` (state from the measurement, swing prediction,
horizon references incl. Appendix-A attitudes, QP vector update, solve, RPM
mapping). Plant integration is not timed. Also reports the one-off set-up
(linearisation, ZOH, condensation, OSQP setup). Measured, never asserted.
"""
from __future__ import annotations

import os
import time

import numpy as np


def _fly(sim: str, seconds: float | None = None):
    from companion.control.factory import make_controller
    from companion.control.interface import Reference
    from sim_bridge.plant.dynamics import Plant
    from sim_bridge.sim.scenario import Scenario, builtin_path

    sc = Scenario.from_toml(builtin_path(sim))
    vehicle = sc.vehicle()
    plant = Plant(vehicle, sc.plant_config())
    plant.reset(sc.quad_position_m, sc.quad_velocity_m_s, sc.payload_relative_velocity_m_s)
    t0 = time.perf_counter()
    ctrl = make_controller("D", vehicle, model_scale=sc.model_scale, rate_hz=sc.controller_rate_hz)
    setup = time.perf_counter() - t0
    sched = sc.make_scheduler(vehicle)
    sched.start(np.array(sc.quad_position_m, float))
    dt = 1.0 / sc.controller_rate_hz
    n = int(round((seconds or sc.duration_s) / dt))
    step_t, solve_t, iters = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        t = k * dt
        s = plant.state.as_dict()
        ref = Reference.from_scheduler(sched.reference(t, s["quad_position"], s["quad_velocity"]))
        a = time.perf_counter()
        out = ctrl.update(t, s, ref)
        step_t[k] = time.perf_counter() - a
        solve_t[k] = out.diagnostics["solve_time_s"]
        iters[k] = out.diagnostics["qp_iterations"]
        plant.step(dt, out.rpm)
    return setup, step_t, solve_t, iters, ctrl.qp_failures


def run(quick: bool = False) -> list[dict]:
    old = None
    if hasattr(os, "sched_getaffinity"):
        old = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(old)})
    try:
        _fly("sim5", 0.5)                                    # warm-up (imports, numba plant)
        setups, steps, solves, its, fails = [], [], [], [], 0
        sims = ("sim5", "sim6") if not quick else ("sim5",)
        for sim in sims:
            for _ in range(1 if quick else 3):
                su, st, so, it, f = _fly(sim, 3.0 if quick else None)
                setups.append(su)
                steps.append(st)
                solves.append(so)
                its.append(it)
                fails += f
    finally:
        if old is not None:
            os.sched_setaffinity(0, old)
    st = np.concatenate(steps) * 1e3
    so = np.concatenate(solves) * 1e3
    it = np.concatenate(its)
    note = f"Controller D, {'/'.join(sims)} closed loop, {st.size} steps, one core, N=20 M=3, {fails} QP failures"
    return [
        {"name": "MPC QP solve (OSQP) median", "value": float(np.median(so)), "unit": "ms", "note": note},
        {"name": "MPC QP solve (OSQP) p99", "value": float(np.percentile(so, 99)), "unit": "ms", "note": note},
        {"name": "MPC QP iterations median", "value": float(np.median(it)), "unit": "iter", "note": note},
        {"name": "MPC whole controller step median", "value": float(np.median(st)), "unit": "ms", "note": note},
        {"name": "MPC whole controller step p99", "value": float(np.percentile(st, 99)), "unit": "ms", "note": note},
        {"name": "MPC set-up (linearise, ZOH, condense, OSQP setup)", "value": float(np.median(setups)) * 1e3,
         "unit": "ms", "note": "once per controller"},
    ]


if __name__ == "__main__":  # pragma: no cover
    for r in run(quick=False):
        print(f"{r['name']:<52} {r['value']:9.4f} {r['unit']}  ({r['note']})")
