"""Responses side by side (docs/sim_bridge.md): takeoff, 5 m north step, 5 m climb, land, a mission leg,
flown by the differential scenarios on ``serve`` and on PX4 SITL on the same physics (px4-sim).

``python tests/support/differential/responses.py`` starts one PX4 (sim_bridge.px4_sim.sitl_runner), runs the
scenarios on both and prints a Markdown table: peak speed, overshoot, 10-90 % rise, settling (within
0.1 m of the final value), peak tilt. Measured, not asserted (the suite compares the traces).
"""
from __future__ import annotations

import asyncio
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from differential.harness import run_on_px4, run_on_serve  # noqa: E402
from differential.scenarios import SCENARIOS  # noqa: E402


def metrics(track, axis: int, t0: float, t1: float, sign: float = 1.0):
    """(peak speed, overshoot, rise 10-90 %, settling to 0.1 m, peak tilt) of ``axis`` over [t0, t1]."""
    a = np.array([r for r in track if t0 <= r[0] <= t1])
    if len(a) < 5:
        return None
    t, x, tilt = a[:, 0], sign * a[:, 1 + axis], a[:, 4]
    x = x - x[0]
    final = x[-1]
    v = np.gradient(x, t)
    rise = np.nan
    if final > 0:
        i10 = np.argmax(x >= 0.1 * final)
        i90 = np.argmax(x >= 0.9 * final)
        rise = t[i90] - t[i10]
    outside = np.nonzero(np.abs(x - final) > 0.1)[0]
    settle = t[outside[-1]] - t[0] if len(outside) else 0.0
    return float(np.max(np.abs(v))), float(max(np.max(x) - final, 0.0)), float(rise), float(settle), float(np.max(tilt))


def main() -> int:
    from sim_bridge.px4_sim.sitl_runner import Px4SitlRun
    wanted = {"takeoff_and_land", "north_step_5m", "climb_5m", "mission_with_rtl"}
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        with Px4SitlRun(Path(tmp), pace_companion=False) as run:
            for name, scenario, _ in SCENARIOS:
                if name in wanted:
                    runs[name] = (asyncio.run(run_on_serve(scenario)), asyncio.run(run_on_px4(scenario, run)))
    print("| response | side | peak speed m/s | overshoot m | rise s | settling s | peak tilt deg |")
    print("|---|---|---|---|---|---|---|")
    for name, (axis, sign, window) in {"takeoff_and_land": (2, -1.0, (0.0, 10.0)),
                                       "north_step_5m": (0, 1.0, None), "climb_5m": (2, -1.0, None),
                                       "mission_with_rtl": (0, 1.0, (0.0, 14.0))}.items():
        for side, tr in zip(("serve", "PX4"), runs[name]):
            w = window
            if w is None:
                t0 = tr.params.get("step_start_s", 0.0)
                w = (t0, t0 + 8.0)
            m = metrics(tr.track, axis, *w, sign=sign)
            cells = " | ".join(f"{x:.2f}" for x in m) if m else "n/a"
            print(f"| {name} | {side} | {cells} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
