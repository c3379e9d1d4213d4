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

This module is slungload's own generator with the same limits and inputs
(not PX4's code): a *carrot* moves towards the target at the cruise speed
(horizontal and vertical limits apart) and stops on it; the setpoint follows
the carrot through a critically damped third-order filter, per axis
``(w / (s + w))^3``, with ``w`` the largest that keeps the peak acceleration
(0.271 v w for a speed step v) and jerk (0.231 v w^2) within the limits. The
filter's impulse response is positive with unit integral, so the setpoint is
a weighted average of past carrot positions: it never overshoots a target.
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


#: peak acceleration and jerk of (w / (s + w))^3 following a unit speed step, per w and w^2
_ACC_PEAK = 2.0 * math.exp(-2.0)
_JERK_PEAK = math.exp(-(2.0 - math.sqrt(2.0))) * ((2.0 - math.sqrt(2.0)) - (2.0 - math.sqrt(2.0)) ** 2 / 2.0)


def filter_bandwidth(speed: float, acc: float, jerk: float) -> float:
    """Largest ``w`` [rad/s] of the third-order filter whose response to a ``speed`` step respects the limits."""
    v = max(speed, 1e-6)
    return min(acc / (_ACC_PEAK * v), math.sqrt(jerk / (_JERK_PEAK * v)))


class PositionSmoother:
    """Virtual setpoint (position, velocity, acceleration) moving towards a target under the limits."""

    def __init__(self):
        self._x = np.zeros((3, 3))          # filter stages 1..3 (rows), axes (columns)
        self._carrot = np.zeros(3)
        self._w = np.array([1.0, 1.0, 1.0])

    @property
    def position(self) -> np.ndarray:
        return self._x[2].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self._w * (self._x[1] - self._x[2])

    @property
    def acceleration(self) -> np.ndarray:
        return self._w ** 2 * (self._x[0] - 2.0 * self._x[1] + self._x[2])

    def reset(self, position, velocity=(0.0, 0.0, 0.0), lim: "SmoothingLimits | None" = None) -> None:
        """Start at ``position`` moving at ``velocity`` with zero acceleration."""
        lim = lim or SmoothingLimits()
        p = np.array(position, dtype=float)
        v = np.array(velocity, dtype=float)
        self._w = self._bandwidths(lim)
        self._x[2] = p
        self._x[1] = p + v / self._w
        self._x[0] = p + 2.0 * v / self._w
        self._carrot = self._x[0].copy()

    @staticmethod
    def _bandwidths(lim: "SmoothingLimits") -> np.ndarray:
        wxy = filter_bandwidth(lim.speed_xy_m_s, lim.acc_xy_m_s2, lim.jerk_m_s3)
        wz = filter_bandwidth(max(lim.speed_up_m_s, lim.speed_down_m_s), min(lim.acc_up_m_s2, lim.acc_down_m_s2),
                              lim.jerk_m_s3)
        return np.array([wxy, wxy, wz])

    def update(self, dt: float, target, lim: "SmoothingLimits") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance by ``dt`` towards ``target`` (3,), NED; returns (position, velocity, acceleration)."""
        tgt = np.asarray(target, dtype=float)
        d = tgt - self._carrot
        dxy = math.hypot(d[0], d[1])
        step_xy = lim.speed_xy_m_s * dt
        if dxy <= step_xy:
            self._carrot[0:2] = tgt[0:2]
        else:
            self._carrot[0:2] += d[0:2] / dxy * step_xy
        step_z = (lim.speed_up_m_s if d[2] < 0 else lim.speed_down_m_s) * dt
        self._carrot[2] = tgt[2] if abs(d[2]) <= step_z else self._carrot[2] + math.copysign(step_z, d[2])
        w = self._w = self._bandwidths(lim)
        n = max(1, int(math.ceil(float(np.max(w)) * dt / 0.05)))
        h = dt / n
        x = self._x
        for _ in range(n):
            x[0] += w * h * (self._carrot - x[0])
            x[1] += w * h * (x[0] - x[1])
            x[2] += w * h * (x[1] - x[2])
        return self.position, self.velocity, self.acceleration
