"""Shaped stop against PX4-like HOLD braking in ``slungload sim``: the table of docs/shaping_trajectory.md.

Each event is flown with Controller C in the closed-loop sim (Pelican, 1 m cable, no noise) to the event,
then stopped three ways: handed to the emulated PX4 of ``serve``/``hitl`` entering HOLD (PX4's cascade, the
loiter point the braking distance ahead, as PX4 v1.17 SITL measured in tests/support/differential), the sim's
``[stop] mode = "hold"`` (the same jerk-limited braking reference, MPC_ACC_HOR 3 m/s^2, MPC_JERK_AUTO
4 m/s^3, flown by Controller C) and ``mode = "shaped"`` (companion.shaped_stop, shaped for ``--target``:
the closed loop's swing mode by default, or the schedule's period). Measured from the event: stopping
distance (largest horizontal excursion from the event's position), peak quadrotor tilt, peak swing,
residual swing (largest swing angle from the moment the stop is at rest until 8 s after the event).

    python -m tools.shaped_stop_table            # markdown table on stdout (2EI schedule)
    python -m tools.shaped_stop_table --kind zv --target schedule
"""
from __future__ import annotations

import argparse
import warnings

from sim_bridge.sim.scenario import Scenario, simulate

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


def scenario(maneuver, stop_s, impulse, mode: str, kind: str, target: str = "closed_loop",
             stop_kind: str = "schedule") -> Scenario:
    end = stop_s if stop_s is not None else maneuver["start_s"] + maneuver["duration_s"]
    d = {"name": f"stop-{mode}", "duration_s": end + WINDOW_S, "noise": {"enabled": False},
         "shaper": {"kind": kind}, "maneuver": [maneuver], "stop": {"mode": mode, "target": target, "kind": stop_kind}}
    if stop_s is not None:
        d["stop"]["at_s"] = stop_s
    if impulse:
        d["plant"] = dict(impulse)
    return Scenario.from_dict(d)


def measure(maneuver, stop_s, impulse, mode: str, kind: str, controller: str = "C",
            target: str = "closed_loop", stop_kind: str = "schedule") -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = simulate(scenario(maneuver, stop_s, impulse, mode, kind, target, stop_kind), controller)
    m = r.metrics
    return {"distance_m": m.get("stop_max_excursion_m"), "tilt_deg": m.get("stop_peak_tilt_deg"),
            "peak_swing_deg": m.get("stop_peak_swing_deg"), "residual_deg": m.get("stop_residual_swing_deg"),
            "speed_m_s": m.get("stop_start_speed_m_s"), "shaper": m.get("stop_shaper"),
            "period_s": m.get("stop_period_s"),
            "duration_s": m.get("stop_duration_s"), "rest_s": m.get("stop_rest_s"), "event_s": m.get("stop_event_s"),
            "stable": m.get("stable")}


def hold_after(maneuver, stop_s, impulse, kind: str, cascade: str, controller: str = "C") -> dict:
    """The vehicle side of a hand-back: the flight flown to the event in the closed-loop sim, then its plant
    state given to the emulated PX4 (``sim_bridge.vehicle.autopilot``, the autopilot ``serve`` and ``hitl`` run)
    entering HOLD there, flown by its ``cascade`` ("px4" as ``serve``, "thesis" as ``hitl``) for WINDOW_S."""
    from companion.envelope import quad_tilt_deg
    from companion.control.gains import ControllerGains
    from sim_bridge.vehicle.autopilot.core import EmulatedAutopilot
    from sim_bridge.vehicle.params import ParamStore
    from sim_bridge.plant.dynamics import Plant
    import math
    import numpy as np

    sc = scenario(maneuver, stop_s, impulse, "none", kind)
    end = stop_s if stop_s is not None else maneuver["start_s"] + maneuver["duration_s"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = simulate(sc.replace(duration_s=end), controller)
    h = {k: np.asarray(v)[-1] for k, v in r.history.items()}
    vehicle = sc.vehicle()
    plant = Plant(vehicle, sc.plant_config().replace(impulse_time_s=None))
    lift = np.array([0.0, 0.0, -20.0])          # HOLD's ground checks need height: the same flight 20 m up
    g3 = lambda pre, names: np.array([h[f"{pre}_{n}"] for n in names])
    plant.reset(quad_position=g3("quad", ("x_m", "y_m", "z_m")) + lift)
    plant.set_state(quad_velocity=g3("quad", ("vx_m_s", "vy_m_s", "vz_m_s")),
                    quad_quaternion=g3("quad", ("qw", "qx", "qy", "qz")),
                    quad_body_rate=g3("quad", ("p_rad_s", "q_rad_s", "r_rad_s")),
                    payload_position=g3("payload", ("x_m", "y_m", "z_m")) + lift,
                    payload_velocity=g3("payload", ("vx_m_s", "vy_m_s", "vz_m_s")),
                    payload_quaternion=g3("payload", ("qw", "qx", "qy", "qz")),
                    payload_body_rate=g3("payload", ("p_rad_s", "q_rad_s", "r_rad_s")),
                    motor_rpm=[h[f"motor_rpm_{i}"] for i in range(4)], time_s=0.0)
    ap = EmulatedAutopilot(vehicle, ParamStore({}), ControllerGains.from_toml(sc.gains_file), rate_hz=100.0,
                           cascade=cascade)
    ap.warm_start(0.0, plant.state)                   # HOLD entered at the hand-back state (as DO_SET_MODE HOLD)
    p0 = np.array(plant.state.quad_position[:2])
    speed = math.hypot(*plant.state.quad_velocity[:2])
    ts, swing, tilt, dist, vel = [], [], [], [], []
    dt = 0.01
    for k in range(int(WINDOW_S / dt) + 1):
        st = plant.state
        ts.append(k * dt)
        swing.append(plant.swing_angle_deg())
        tilt.append(quad_tilt_deg(st.quad_quaternion))
        dist.append(float(np.hypot(*(np.asarray(st.quad_position[:2]) - p0))))
        vel.append(float(np.linalg.norm(st.quad_velocity)))
        rpm, _ = ap.update(k * dt, st)
        plant.step(dt, rpm)
    ts, swing, vel = np.array(ts), np.array(swing), np.array(vel)
    # rest: the vehicle's speed first below 0.3 m/s after the peak of braking (HOLD has no planned end)
    slow = np.nonzero(vel < 0.3)[0]
    rest_i = int(slow[0]) if slow.size else len(ts) - 1
    return {"distance_m": round(max(dist), 3), "tilt_deg": round(max(tilt), 2),
            "peak_swing_deg": round(float(swing.max()), 3),
            "residual_deg": round(float(swing[rest_i:].max()), 3), "speed_m_s": round(speed, 3),
            "shaper": None, "duration_s": None, "rest_s": round(float(ts[rest_i]), 2),
            "mode_end": ap.mode, "crashed": bool(getattr(ap, "crashed", False))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", default="2ei", help="the schedule's shaper (the stop uses it), default 2ei")
    ap.add_argument("--controller", default="C")
    ap.add_argument("--target", default="closed_loop", choices=("closed_loop", "schedule"),
                    help="the period the shaped stop aims at ([stop] target), default closed_loop")
    ap.add_argument("--stop-kind", default="schedule",
                    help="the shaped stop's shaper ([stop] kind): the schedule's (default), or zv, 2ei, ...")
    args = ap.parse_args(argv)
    print(f"| event | speed [m/s] | stop | distance [m] | peak tilt [deg] | peak swing [deg] | residual [deg] |")
    print("|---|---|---|---|---|---|---|")
    for label, man, stop_s, imp in EVENTS:
        for mode in ("px4", "hold", "shaped"):
            if mode == "px4":
                r = hold_after(man, stop_s, imp, args.kind, mode, args.controller)
                name = "hand-back to HOLD (serve's autopilot, PX4 cascade)"
            else:
                r = measure(man, stop_s, imp, mode, args.kind, args.controller, args.target,
                            args.stop_kind)
                name = ("sim HOLD braking, Controller " + args.controller if mode == "hold"
                        else f"shaped stop, {r['shaper']} at {r['period_s']} s, {r['duration_s']} s")
            print(f"| {label} | {r['speed_m_s']} | {name} | {r['distance_m']} | {r['tilt_deg']} | "
                  f"{r['peak_swing_deg']} | {r['residual_deg']} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
