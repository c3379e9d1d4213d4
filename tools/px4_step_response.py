"""Step responses of the slung load under the emulated PX4's own control, measured.

``python -m tools.px4_step_response`` hovers the default vehicle (PX4 cascade, PX4
defaults) airborne at 10 m in lockstep, then holds an offboard position setpoint 5 m
north, or 5 m up, for 20 s (a raw step, as MAVSDK's ``set_position_ned`` sends it: PX4
flies offboard setpoints without trajectory smoothing) and prints, per step, what PX4's
limits predict beside what the plant did: peak speed, overshoot, 10-90 % rise time,
settling time (within 0.1 m for good), peak tilt, peak and residual swing angle
(eq. (3.49)), and the payload's peak swing relative to the quadrotor. The emulated PX4
knows nothing of the payload: whatever swing there is, is physics.
"""
from __future__ import annotations

import math

import numpy as np

from companion.frames import quat_to_rotation

G = 9.81


def _step(axis: int, delta_m: float, seconds: float = 20.0):
    from sim_bridge.vehicle.autopilot import PositionSetpoint
    from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig

    v = SimVehicle(config=VehicleConfig(links=(), lockstep=True, start="air", altitude_m=10.0))
    ap = v.autopilot
    p0 = np.array(v.plant.state.quad_position)
    target = p0.copy()
    target[axis] += delta_m
    sp = PositionSetpoint(target, np.full(3, np.nan), np.full(3, np.nan), 0.0, math.nan)
    hold = PositionSetpoint(p0.copy(), np.full(3, np.nan), np.full(3, np.nan), 0.0, math.nan)
    for _ in range(3):                      # the stream PX4 wants before OFFBOARD
        ap.accept_setpoint(v.time_s, hold)
        v.step()
    result, text = ap.request_mode("OFFBOARD", v.time_s, v.plant.state)
    if result != 0:
        raise RuntimeError(f"OFFBOARD refused: {text}")
    t0 = v.time_s
    rows = []
    for _ in range(int(seconds / v.dt)):
        ap.accept_setpoint(v.time_s, sp)
        v.step()
        s = v.plant.state
        tilt = math.degrees(math.acos(min(1.0, float(quat_to_rotation(s.quad_quaternion)[2, 2]))))
        rows.append((v.time_s - t0, float(s.quad_position[axis] - p0[axis]), float(s.quad_velocity[axis]), tilt,
                     v.plant.swing_angle_deg()))
    return np.array(rows), v


def measure(axis: int, delta_m: float) -> dict:
    r, v = _step(axis, delta_m)
    t, x, vel, tilt, swing = r.T
    sgn = math.copysign(1.0, delta_m)
    x, vel = sgn * x, sgn * vel
    d = abs(delta_m)
    rise = t[np.argmax(x >= 0.9 * d)] - t[np.argmax(x >= 0.1 * d)]
    outside = np.nonzero(np.abs(x - d) > 0.1)[0]
    settle = float(t[outside[-1]]) if len(outside) else 0.0
    return {"peak_speed_m_s": float(vel.max()), "overshoot_m": float(max(0.0, x.max() - d)),
            "rise_10_90_s": float(rise), "settle_0.1m_s": settle, "peak_tilt_deg": float(tilt.max()),
            "peak_swing_deg": float(swing.max()), "swing_after_10s_deg": float(swing[t >= 10.0].max()),
            "swing_at_20s_deg": float(swing[-1]), "params": v.params}


def predictions(p, axis: int, delta_m: float) -> dict:
    """What PX4's limits say: initial velocity setpoint and acceleration, the tilt they need."""
    if axis < 2:
        v_sp = min(p["MPC_XY_P"] * abs(delta_m), p["MPC_XY_VEL_MAX"])
        a = p["MPC_XY_VEL_P_ACC"] * v_sp
        tilt = min(math.degrees(math.atan2(a, G)), p["MPC_TILTMAX_AIR"])
        return {"v_sp_m_s": v_sp, "acc_m_s2": min(a, G * math.tan(math.radians(p["MPC_TILTMAX_AIR"]))),
                "tilt_deg": tilt, "static_swing_deg": tilt}
    v_sp = min(p["MPC_Z_P"] * abs(delta_m), p["MPC_Z_VEL_MAX_UP" if delta_m < 0 else "MPC_Z_VEL_MAX_DN"])
    a = p["MPC_Z_VEL_P_ACC"] * v_sp
    thrust = p["MPC_THR_HOVER"] * (1.0 + a / G)
    return {"v_sp_m_s": v_sp, "acc_m_s2": a, "thrust": min(thrust, p["MPC_THR_MAX"]), "tilt_deg": 0.0}


def main() -> None:
    for name, axis, delta in (("5 m north", 0, 5.0), ("5 m climb", 2, -5.0)):
        m = measure(axis, delta)
        pr = predictions(m.pop("params"), axis, delta)
        print(f"{name}: predicted " + ", ".join(f"{k}={v:.2f}" for k, v in pr.items()))
        print(f"{name}: measured  " + ", ".join(f"{k}={v:.2f}" for k, v in m.items()))


if __name__ == "__main__":
    main()
