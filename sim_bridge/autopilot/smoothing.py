"""Jerk-limited trajectory towards a target point, for PX4's autonomous modes (flight_mode_manager), no I/O.

PX4's auto flight tasks (FlightTaskAuto: takeoff, waypoints, goto/reposition,
RTL, orbit entry) do not hand the raw target to the position controller: a
trajectory generator (``PositionSmoothing`` / ``VelocitySmoothing``) moves a
virtual setpoint towards it with the speed limited to the cruise speed
(MPC_XY_CRUISE horizontally, MPC_Z_V_AUTO_UP / _DN vertically), the
acceleration to MPC_ACC_HOR (MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX vertically)
and the jerk to MPC_JERK_AUTO, braking so as to stop at the target. The
position controller then receives position, velocity and acceleration of
that virtual setpoint (feed-forward).

This module is slungload's own, simpler generator with the same limits and
inputs (not PX4's code): per tick the desired velocity points at the target
with the braking speed ``sqrt(a d)`` (half the kinematic limit, which leaves
room for the jerk-limited acceleration to follow), capped at the cruise
speed; the acceleration moves towards ``(v_des - v) / tau`` (``tau = a / j``)
by at most ``j dt`` and is capped at the acceleration limit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SmoothingLimits:
    speed_xy_m_s: float = 5.0          # MPC_XY_CRUISE
    speed_up_m_s: float = 3.0          # MPC_Z_V_AUTO_UP
    speed_down_m_s: float = 1.5        # MPC_Z_V_AUTO_DN
    acc_xy_m_s2: float = 3.0           # MPC_ACC_HOR
    acc_up_m_s2: float = 4.0           # MPC_ACC_UP_MAX
    acc_down_m_s2: float = 3.0         # MPC_ACC_DOWN_MAX
    jerk_m_s3: float = 4.0             # MPC_JERK_AUTO


class PositionSmoother:
    """Virtual setpoint (position, velocity, acceleration) moving towards a target under the limits."""

    def __init__(self):
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self.acceleration = np.zeros(3)

    def reset(self, position, velocity=(0.0, 0.0, 0.0)) -> None:
        self.position = np.array(position, dtype=float)
        self.velocity = np.array(velocity, dtype=float)
        self.acceleration = np.zeros(3)

    def update(self, dt: float, target, lim: SmoothingLimits) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance by ``dt`` towards ``target`` (3,), NED; returns (position, velocity, acceleration)."""
        tgt = np.asarray(target, dtype=float)
        d = tgt - self.position
        v_des = np.zeros(3)
        dxy = math.hypot(d[0], d[1])
        if dxy > 1e-9:
            s = min(lim.speed_xy_m_s, math.sqrt(lim.acc_xy_m_s2 * dxy))
            v_des[0:2] = d[0:2] / dxy * s
        if abs(d[2]) > 1e-9:
            up = d[2] < 0.0
            a = lim.acc_up_m_s2 if up else lim.acc_down_m_s2
            s = min(lim.speed_up_m_s if up else lim.speed_down_m_s, math.sqrt(a * abs(d[2])))
            v_des[2] = math.copysign(s, d[2])
        j = lim.jerk_m_s3
        for axes, a_max in ((slice(0, 2), lim.acc_xy_m_s2), (slice(2, 3), max(lim.acc_up_m_s2, lim.acc_down_m_s2))):
            tau = max(a_max / j, 1e-3)
            a_des = (v_des[axes] - self.velocity[axes]) / tau
            n = float(np.linalg.norm(a_des))
            if n > a_max:
                a_des *= a_max / n
            da = a_des - self.acceleration[axes]
            n = float(np.linalg.norm(da))
            if n > j * dt:
                da *= j * dt / n
            self.acceleration[axes] += da
        self.velocity += self.acceleration * dt
        self.position += self.velocity * dt
        # arrived: snap (avoids a creeping approach)
        if float(np.linalg.norm(tgt - self.position)) < 0.01 and float(np.linalg.norm(self.velocity)) < 0.05:
            self.position = tgt.copy()
            self.velocity[:] = 0.0
            self.acceleration[:] = 0.0
        return self.position.copy(), self.velocity.copy(), self.acceleration.copy()
