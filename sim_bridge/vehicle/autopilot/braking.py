"""PX4's braking onto its loiter point when HOLD is entered while moving, no I/O.

PX4's navigator places the loiter point the braking distance ahead
(:func:`sim_bridge.vehicle.autopilot.navigation.braking_stop_position`) and its auto flight task flies there on a
jerk-limited trajectory: the speed towards the point is limited to the largest from which it can still stop
on it (TrajMath's ``computeMaxSpeedFromDistance``), and that speed is tracked under MPC_ACC_HOR and
MPC_JERK_AUTO (the position smoothing of FlightTaskAuto). Measured on PX4 v1.17 SITL
(tests/support/differential, ``hold_from_3m_s``): from 3.2 m/s it tilts to 15.8 deg and rests 3.68 m ahead.

This is slungload's own generator with those limits and inputs (not PX4's code): per axis, a time-optimal
jerk-limited tracker of the stoppable speed ``v(d)`` towards the point, the limits scaled by the axis's share
of the horizontal path so the axes stay on the straight line from the entry to the point.
"""
from __future__ import annotations

import math

import numpy as np

#: integration step of the tracker [s] (the autopilot ticks at 100-250 Hz)
SUBSTEP_S = 0.002
#: at rest on the point: distance [m] and speed [m/s] below which the profile ends on it
ARRIVED_M = 1e-3
ARRIVED_M_S = 1e-3


def max_speed_from_distance(jerk_m_s3: float, acc_m_s2: float, distance_m: float, final_speed_m_s: float = 0.0):
    """The largest speed [m/s] from which a jerk- and acceleration-limited brake stops (reaches ``final_speed_m_s``)
    within ``distance_m``: the positive root of ``v^2 + (4 a^2 / j) v - (2 a d + v_f^2) = 0`` (PX4's TrajMath
    ``computeMaxSpeedFromDistance``; its ``4 a^2 / j`` term is the margin for the acceleration ramp)."""
    b = 4.0 * acc_m_s2 * acc_m_s2 / jerk_m_s3
    c = -2.0 * acc_m_s2 * max(distance_m, 0.0) - final_speed_m_s * final_speed_m_s
    return 0.5 * (-b + math.sqrt(b * b - 4.0 * c))          # c <= 0: the discriminant is at least b^2


class BrakingProfile:
    """Virtual setpoint (position, velocity, acceleration) from the entry state onto ``target``, NED [m]."""

    def __init__(self, position, velocity, target, acc_xy_m_s2: float, jerk_m_s3: float,
                 acc_z_m_s2: float | None = None):
        p = np.asarray(position, dtype=float)
        self.target = np.asarray(target, dtype=float).copy()
        self._s = p.copy()                                  # setpoint position, velocity, acceleration per axis
        self._v = np.asarray(velocity, dtype=float).copy()
        self._a = np.zeros(3)
        d = self.target - p
        dxy = math.hypot(d[0], d[1])
        share = (abs(d[0]) / dxy, abs(d[1]) / dxy) if dxy > 0.0 else (0.0, 0.0)
        az = acc_xy_m_s2 if acc_z_m_s2 is None else acc_z_m_s2
        self._acc = np.array([acc_xy_m_s2 * share[0], acc_xy_m_s2 * share[1], az])
        self._jerk = np.array([jerk_m_s3 * share[0], jerk_m_s3 * share[1], jerk_m_s3])
        #: the axes that move: a horizontal axis with no share of the path is on the point already
        self._axes = [i for i in range(3) if self._jerk[i] > 0.0]
        self.done = False

    @property
    def position(self) -> np.ndarray:
        return self._s.copy()

    @property
    def velocity(self) -> np.ndarray:
        return self._v.copy()

    @property
    def acceleration(self) -> np.ndarray:
        return self._a.copy()

    def _step(self, h: float) -> None:
        s, v, a, j, amax = self._s, self._v, self._a, self._jerk, self._acc
        for i in self._axes:
            rem = self.target[i] - s[i]
            v_des = math.copysign(max_speed_from_distance(j[i], amax[i], abs(rem)), rem)
            dv = v_des - v[i]
            # accelerate towards v_des, easing off so the acceleration is zero when it is reached
            a_des = math.copysign(min(amax[i], math.sqrt(2.0 * j[i] * abs(dv))), dv)
            jerk = max(-j[i], min(j[i], (a_des - a[i]) / h))
            s[i] += v[i] * h + 0.5 * a[i] * h * h + jerk * h ** 3 / 6.0
            v[i] += a[i] * h + 0.5 * jerk * h * h
            a[i] += jerk * h

    def update(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance by ``dt`` [s]; returns (position, velocity, acceleration). ``done`` once at rest on the point."""
        if not self.done:
            n = max(1, int(math.ceil(dt / SUBSTEP_S - 1e-9)))
            for _ in range(n):
                self._step(dt / n)
            if (float(np.max(np.abs(self.target - self._s))) < ARRIVED_M
                    and float(np.max(np.abs(self._v))) < ARRIVED_M_S):
                self._s, self._v, self._a = self.target.copy(), np.zeros(3), np.zeros(3)
                self.done = True
        return self.position, self.velocity, self.acceleration
