"""Swing prediction of thesis sec. 3.3.1.1, eqs. (3.28)-(3.33).

A second-order model of the payload driven by the desired quadrotor position,

    d/dt xdot^dp = (2 pi / T_d)^2 (x^dq - x^dp)        (3.30), same for y,

with z^dp from the length constraint (3.31) (payload *below*, NED +z) and
zdot^dp from the velocity constraint (3.32). When no accelerating maneuver is
flown the at-rest reference (3.33) is used instead, and a new prediction starts
from ``x^dp = x^dq, xdot^dp = xdot^dq`` (the thesis's initial conditions).

The model is integrated here, online, at the controller's own rate, exactly as
the companion computer does it (the thesis integrated it with the plant's ODE).
We integrate the horizontal offset ``e = x^dp - x^dq``, which obeys
``e_ddot = -w^2 e - xddot^dq``, *exactly* for a reference acceleration that is
linear over each step (first-order hold between successive controller samples):
for the quintic, shaped trajectories the remaining error is O(dt^2) in the
acceleration's curvature and the prediction keeps the shaper's zero residual.
"""
from __future__ import annotations

import math


def advance_offset(w, w2, h, a0, a1, e, v):
    """Exact solution over ``h`` of eq. (3.30) for the offset, ``e'' = -w^2 e - a(t)``, with the
    reference acceleration ``a`` linear from ``a0`` to ``a1``; returns ``(e, edot)`` at the end.

    Scalar and plain, so that the compiled Controller C (``companion.control.kernel_c``) compiles
    this same function instead of keeping a copy.
    """
    s = (a1 - a0) / h
    u0 = e + a0 / w2
    ud0 = v + s / w2
    c, sn = math.cos(w * h), math.sin(w * h)
    u = u0 * c + ud0 / w * sn
    ud = -u0 * w * sn + ud0 * c
    return u - a1 / w2, ud - s / w2


class SwingPredictor:
    """Online swing-reference model of eqs. (3.28)-(3.33).

    Parameters
    ----------
    pendulum_length_m : float
        l of eq. (3.20) (the value the shaper was designed with).
    swing_period_s : float
        T_d of eq. (3.20).
    """

    __slots__ = ("l", "w", "w2", "active", "ex", "ey", "vx", "vy", "ax_prev", "ay_prev", "t_prev")

    def __init__(self, pendulum_length_m: float, swing_period_s: float):
        if not (pendulum_length_m > 0 and swing_period_s > 0):
            raise ValueError("pendulum_length_m and swing_period_s must be > 0")
        self.l = float(pendulum_length_m)
        self.w = 2.0 * math.pi / float(swing_period_s)
        self.w2 = self.w * self.w
        self.reset()

    def reset(self) -> None:
        """Back to the at-rest reference (3.33); the next maneuver restarts the model."""
        self.active = False
        self.ex = self.ey = self.vx = self.vy = 0.0
        self.ax_prev = self.ay_prev = 0.0
        self.t_prev = None

    def _start(self, t, ax, ay):
        # initial conditions x^dp = x^dq, xdot^dp = xdot^dq  =>  e = 0, edot = 0
        self.active = True
        self.ex = self.ey = self.vx = self.vy = 0.0
        self.ax_prev, self.ay_prev, self.t_prev = ax, ay, t

    def _advance(self, h, a0, a1, e, v):
        """Exact solution over h of e'' = -w^2 e - a(t), a linear from a0 to a1 (:func:`advance_offset`)."""
        return advance_offset(self.w, self.w2, h, a0, a1, e, v)

    def update(self, t_s, ref_position, ref_velocity, ref_acceleration, maneuvering=True):
        """Advance to ``t_s`` and return the payload reference (r^dp, v^dp) as tuples.

        Parameters
        ----------
        t_s : float
            Current time [s].
        ref_position, ref_velocity, ref_acceleration : 3-sequences
            r^dq [m], v^dq [m/s], a^dq [m/s^2] of the trajectory at ``t_s``.
        maneuvering : bool
            True while an accelerating (shaped) maneuver is flown; False selects (3.33).
        """
        ax, ay = float(ref_acceleration[0]), float(ref_acceleration[1])
        if not maneuvering:
            self.active = False
            return self.at_rest(ref_position, ref_velocity)
        if not self.active or self.t_prev is None:
            self._start(t_s, ax, ay)
        else:
            h = t_s - self.t_prev
            if h > 0.0:
                self.ex, self.vx = self._advance(h, self.ax_prev, ax, self.ex, self.vx)
                self.ey, self.vy = self._advance(h, self.ay_prev, ay, self.ey, self.vy)
                self.ax_prev, self.ay_prev, self.t_prev = ax, ay, t_s
        return self.payload_reference(ref_position, ref_velocity)

    def at_rest(self, ref_position, ref_velocity):
        """Eq. (3.33): payload straight below, same velocity as the quadrotor reference."""
        p, v = ref_position, ref_velocity
        return ((float(p[0]), float(p[1]), float(p[2]) + self.l),
                (float(v[0]), float(v[1]), float(v[2])))

    def payload_reference(self, ref_position, ref_velocity):
        """r^dp, v^dp from the current offsets with constraints (3.31)-(3.32)."""
        ex, ey, vx, vy, l = self.ex, self.ey, self.vx, self.vy, self.l
        rho2 = (ex * ex + ey * ey) / (l * l)
        if rho2 > 0.9999:                      # prediction beyond 89 deg: clamp the offset
            k = math.sqrt(0.9999 / rho2)
            ex, ey, rho2 = ex * k, ey * k, 0.9999
        ez = l * math.sqrt(1.0 - rho2)          # (3.31), payload below (NED +z)
        vz = -(ex * vx + ey * vy) / ez          # (3.32)
        p, v = ref_position, ref_velocity
        return ((float(p[0]) + ex, float(p[1]) + ey, float(p[2]) + ez),
                (float(v[0]) + vx, float(v[1]) + vy, float(v[2]) + vz))

    @property
    def swing_angle_deg(self) -> float:
        """Angle of the predicted cable from the down axis [deg] (0 at rest)."""
        if not self.active:
            return 0.0
        rho = math.sqrt(self.ex * self.ex + self.ey * self.ey) / self.l
        return math.degrees(math.asin(min(1.0, rho)))
