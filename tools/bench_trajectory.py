"""Speed of the input-shaped trajectory generator (Algorithms 1 and 2, sec. 2.3.2).

Median wall time per call, measured over batches (each batch's mean per call,
then the median over batches), in microseconds, on this machine's Python:

* Algorithm 1: :func:`companion.trajectory.plan` for the three axes with the
  two-hump EI shaper (the thesis's PixRacer needed about 1.5 ms);
* Algorithm 2: one :meth:`ShapedTrajectory.sample` at a scalar time (what a
  controller calls at 100-250 Hz), and per time point for a 1000-point array;
* the feasibility check of :func:`companion.feasibility.check_feasibility`.

Measured, never asserted.
"""
from __future__ import annotations

import statistics
import time
import warnings

import numpy as np


def _median_us(fn, calls: int, batches: int) -> float:
    per_call = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        per_call.append((time.perf_counter() - t0) / calls * 1e6)
    return statistics.median(per_call)


def run(quick: bool = False) -> list[dict]:
    from companion.feasibility import check_feasibility
    from companion.shaping import make_shaper
    from companion.trajectory import plan

    calls, batches = (200, 5) if quick else (2000, 15)
    shaper = make_shaper("2ei", 1.4192)
    zv = make_shaper("zv", 1.4192)
    start = {"position": np.zeros(3), "velocity": np.array([-3.0, 0.0, 0.0]), "acceleration": np.zeros(3)}
    end = {"position": np.array([20.0, -15.0, 0.0]), "velocity": np.array([-2.0, 3.0, 0.0]),
           "acceleration": np.zeros(3)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traj = plan(start, end, 10.0, shaper)
    rows = []
    note = "sec. 2.3.3 non-rest-to-rest maneuver, 3 axes, 10 s"
    rows.append({"name": "Algorithm 1 (plan), 2EI shaper, 3 axes",
                 "value": _median_us(lambda: plan(start, end, 10.0, shaper), calls, batches),
                 "unit": "us", "note": note + "; thesis PixRacer ~1500 us"})
    rows.append({"name": "Algorithm 1 (plan), ZV shaper, 3 axes",
                 "value": _median_us(lambda: plan(start, end, 10.0, zv), calls, batches),
                 "unit": "us", "note": note})
    ts = iter(np.random.default_rng(0).uniform(-1.0, 11.0, calls * batches * 2).tolist())
    rows.append({"name": "Algorithm 2 (sample), scalar t, 2EI",
                 "value": _median_us(lambda: traj.sample(next(ts)), calls, batches),
                 "unit": "us", "note": "position..snap on 3 axes at one time"})
    grid = np.linspace(0.0, 10.0, 1000)
    rows.append({"name": "Algorithm 2 (sample), 1000-point array, per point",
                 "value": _median_us(lambda: traj.sample(grid), max(calls // 20, 5), batches) / grid.size,
                 "unit": "us", "note": "vectorised evaluation"})
    rows.append({"name": "feasibility check (Mueller et al.), 2EI plan",
                 "value": _median_us(lambda: check_feasibility(traj, 5.0, 20.0, 3.0), max(calls // 20, 5), batches),
                 "unit": "us", "note": "thrust in [5, 20] m/s^2, body rate <= 3 rad/s; proven feasible"})
    return rows


if __name__ == "__main__":  # pragma: no cover
    for r in run(quick=False):
        print(f"{r['name']:<52} {r['value']:10.2f} {r['unit']}  ({r['note']})")
