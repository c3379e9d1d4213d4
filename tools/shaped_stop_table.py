"""Shaped stop against PX4-like HOLD braking in ``slungload sim`` (issue 27): the table of docs/shaping_trajectory.md.

Each event is flown twice with Controller C in the closed-loop sim (Pelican, 1 m cable, no noise):
``[stop] mode = "shaped"`` (companion.shaped_stop) and ``mode = "hold"`` (the emulated PX4 HOLD:
jerk-limited virtual setpoint, MPC_ACC_HOR 3 m/s^2, MPC_JERK_AUTO 4 m/s^3, back to where HOLD was
entered). Measured from the event: stopping distance (largest horizontal excursion from the event's
position), peak quadrotor tilt, peak swing, residual swing (largest swing angle from the moment the
stop's reference is at rest until 8 s after the event).

    python -m tools.shaped_stop_table            # markdown table on stdout
"""
from __future__ import annotations

import argparse
import warnings

from sim_bridge.scenario import Scenario, simulate

WINDOW_S = 8.0

#: (label, maneuver, stop time or None for the schedule's end, plant impulse or None, schedule shaper)
EVENTS = (
    ("end at 2 m/s, 3 m/s^2", {"start_s": 0.0, "duration_s": 8.0, "position_m": [10.0, 0.0, 0.0],
                               "velocity_m_s": [2.0, 0.0, 0.0], "acceleration_m_s2": [3.0, 0.0, 0.0]}, None, None),
    ("interrupt at 3 m/s", {"start_s": 0.0, "duration_s": 12.0, "position_m": [15.6, 0.0, 0.0]}, 6.0, None),
    ("interrupt at 6 m/s", {"start_s": 0.0, "duration_s": 12.0, "position_m": [31.2, 0.0, 0.0]}, 6.0, None),
    ("breach (payload struck at 6 m/s)", {"start_s": 0.0, "duration_s": 12.0, "position_m": [31.2, 0.0, 0.0]},
     6.05, {"impulse_time_s": 6.0, "impulse_N_s": [0.0, 0.8, 0.0]}),
)


def scenario(maneuver, stop_s, impulse, mode: str, kind: str) -> Scenario:
    end = stop_s if stop_s is not None else maneuver["start_s"] + maneuver["duration_s"]
    d = {"name": f"stop-{mode}", "duration_s": end + WINDOW_S, "noise": {"enabled": False},
         "shaper": {"kind": kind}, "maneuver": [maneuver], "stop": {"mode": mode}}
    if stop_s is not None:
        d["stop"]["at_s"] = stop_s
    if impulse:
        d["plant"] = dict(impulse)
    return Scenario.from_dict(d)


def measure(maneuver, stop_s, impulse, mode: str, kind: str, controller: str = "C") -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = simulate(scenario(maneuver, stop_s, impulse, mode, kind), controller)
    m = r.metrics
    return {"distance_m": m.get("stop_max_excursion_m"), "tilt_deg": m.get("stop_peak_tilt_deg"),
            "peak_swing_deg": m.get("stop_peak_swing_deg"), "residual_deg": m.get("stop_residual_swing_deg"),
            "speed_m_s": m.get("stop_start_speed_m_s"), "shaper": m.get("stop_shaper"),
            "duration_s": m.get("stop_duration_s"), "rest_s": m.get("stop_rest_s"), "event_s": m.get("stop_event_s"),
            "stable": m.get("stable")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", default="2ei", help="the schedule's shaper (the stop uses it), default 2ei")
    ap.add_argument("--controller", default="C")
    args = ap.parse_args(argv)
    print(f"| event | speed [m/s] | stop | distance [m] | peak tilt [deg] | peak swing [deg] | residual [deg] |")
    print("|---|---|---|---|---|---|---|")
    for label, man, stop_s, imp in EVENTS:
        for mode in ("hold", "shaped"):
            r = measure(man, stop_s, imp, mode, args.kind, args.controller)
            name = "HOLD" if mode == "hold" else f"shaped {r['shaper']} {r['duration_s']} s"
            print(f"| {label} | {r['speed_m_s']} | {name} | {r['distance_m']} | {r['tilt_deg']} | "
                  f"{r['peak_swing_deg']} | {r['residual_deg']} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
