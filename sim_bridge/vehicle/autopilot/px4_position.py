"""PX4's multicopter position controller (mc_pos_control ``PositionControl`` + ``ControlMath``), no I/O.

Written from PX4-Autopilot's ``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``
and ``ControlMath.cpp`` (facts and equations; our own code). Not a thesis model:
the thesis flies its own cascade (Table 3.2, ``sim_bridge.vehicle.autopilot.thesis``).

Setpoint semantics (PX4 ``trajectory_setpoint``): any component of position,
velocity and acceleration may be NaN (not controlled). A position error adds a
velocity ``MPC_*_P (p_sp - p)`` to the velocity setpoint (feed-forward when
both are given; NaN velocity takes it); horizontal velocity is limited to
MPC_XY_VEL_MAX giving priority to the position-error part, vertical to
MPC_Z_VEL_MAX_UP / _DN. The velocity PID (gains in m/s^2 per m/s) gives an
acceleration added to the acceleration setpoint (the thrust is then
``MPC_THR_HOVER`` per g); the acceleration becomes a thrust vector with the body z axis
tilted at most MPC_TILTMAX_AIR, the vertical thrust saturated to
[MPC_THR_MIN, MPC_THR_MAX] keeping a horizontal margin MPC_THR_XY_MARG, and the
horizontal part to what is left. Anti-windup as PX4: vertical integration stops in
saturation (and the vertical integral is limited to one g), horizontal uses tracking
anti-windup in acceleration units (gain 2 / MPC_XY_VEL_P_ACC times the acceleration
setpoint the limited thrust does not produce).

Thrust is normalised (0..1 of full collective thrust, the scale of
``companion.mavlink.output_mapping``); NED frame, so "up" thrust is negative z.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.frames import rotation_to_quat

G = 9.80665     # CONSTANTS_ONE_G of PX4


@dataclass(frozen=True)
class PositionGains:
    """The mc_pos_control parameters, PX4 names in the docstring (defaults are PX4's)."""

    pos_p: tuple[float, float, float] = (0.95, 0.95, 1.0)         # MPC_XY_P, MPC_XY_P, MPC_Z_P
    vel_p: tuple[float, float, float] = (1.8, 1.8, 4.0)           # MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC
    vel_i: tuple[float, float, float] = (0.4, 0.4, 2.0)           # MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC
    vel_d: tuple[float, float, float] = (0.2, 0.2, 0.0)           # MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC
    vel_max_xy_m_s: float = 12.0                                  # MPC_XY_VEL_MAX
    vel_max_up_m_s: float = 3.0                                   # MPC_Z_VEL_MAX_UP
    vel_max_down_m_s: float = 1.5                                 # MPC_Z_VEL_MAX_DN
    tilt_max_rad: float = math.radians(45.0)                      # MPC_TILTMAX_AIR
    hover_thrust: float = 0.5                                     # MPC_THR_HOVER
    thrust_min: float = 0.12                                      # MPC_THR_MIN
    thrust_max: float = 1.0                                       # MPC_THR_MAX
    thrust_xy_margin: float = 0.3                                 # MPC_THR_XY_MARG

    @classmethod
    def from_params(cls, p) -> "PositionGains":
        xy, z = p["MPC_XY_P"], p["MPC_Z_P"]
        return cls((xy, xy, z),
                   (p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_VEL_P_ACC"]),
                   (p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_Z_VEL_I_ACC"]),
                   (p["MPC_XY_VEL_D_ACC"], p["MPC_XY_VEL_D_ACC"], p["MPC_Z_VEL_D_ACC"]),
                   p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"],
                   math.radians(p["MPC_TILTMAX_AIR"]), p["MPC_THR_HOVER"], p["MPC_THR_MIN"], p["MPC_THR_MAX"],
                   p["MPC_THR_XY_MARG"])


def _add_if_not_nan(sp: np.ndarray, add: np.ndarray) -> np.ndarray:
    """PX4's ``_addIfNotNanVector``: NaN setpoint takes the addition; a NaN addition changes nothing."""
    out = sp.copy()
    for i in range(3):
        if math.isfinite(out[i]) and math.isfinite(add[i]):
            out[i] += add[i]
        elif not math.isfinite(out[i]):
            out[i] = add[i]
    return out


def constrain_xy(v0: np.ndarray, v1: np.ndarray, vmax: float) -> np.ndarray:
    """``ControlMath::constrainXY``: ``v0 + v1`` limited to ``vmax``, keeping ``v0`` (priority) first."""
    s = v0 + v1
    if np.linalg.norm(s) <= vmax:
        return s
    n0 = np.linalg.norm(v0)
    if n0 >= vmax:
        return v0 / n0 * vmax
    if np.linalg.norm(v1 - v0) < 0.001:
        return v0 / n0 * vmax
    if n0 < 0.001:
        return v1 / np.linalg.norm(v1) * vmax
    u1 = v1 / np.linalg.norm(v1)
    m = float(u1 @ v0)
    c = float(v0 @ v0) - vmax * vmax
    return v0 + u1 * (-m + math.sqrt(m * m - c))


def limit_tilt(body_z: np.ndarray, world_z: np.ndarray, max_angle_rad: float) -> np.ndarray:
    """``ControlMath::limitTilt``: rotate ``body_z`` towards ``world_z`` so that their angle <= the maximum."""
    dot = min(1.0, max(-1.0, float(body_z @ world_z)))
    angle = math.acos(dot)
    if angle <= max_angle_rad:
        return body_z
    rej = body_z - dot * world_z
    n = np.linalg.norm(rej)
    if n < 1e-9:
        return body_z
    rej /= n
    return math.cos(max_angle_rad) * world_z + math.sin(max_angle_rad) * rej


def bodyz_to_quaternion(body_z: np.ndarray, yaw_rad: float) -> np.ndarray:
    """``ControlMath::bodyzToAttitude``: attitude (w, x, y, z) with body z along ``body_z`` and heading ``yaw``.

    ``body_z`` is the desired body z axis in NED (for thrust ``T``, ``-T``).
    """
    bz = np.array(body_z, dtype=float)
    if float(bz @ bz) < 1e-12:
        bz = np.array([0.0, 0.0, 1.0])
    bz /= np.linalg.norm(bz)
    y_c = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
    bx = np.cross(y_c, bz)
    if bz[2] < 0.0:
        bx = -bx
    if abs(bz[2]) < 1e-6:
        bx = np.array([0.0, 0.0, 1.0])
    bx /= np.linalg.norm(bx)
    by = np.cross(bz, bx)
    return rotation_to_quat(np.column_stack((bx, by, bz)))


class PositionControl:
    """One PX4 position/velocity/acceleration controller instance (its velocity integrator is the state)."""

    def __init__(self):
        self.vel_int = np.zeros(3)
        self.vel_sp = np.full(3, np.nan)
        self.acc_sp = np.full(3, np.nan)
        self.thr_sp = np.zeros(3)

    def reset(self) -> None:
        self.vel_int[:] = 0.0

    def update(self, dt: float, gains: PositionGains, position, velocity, acceleration,
               pos_sp, vel_sp, acc_sp) -> np.ndarray:
        """One step; returns the normalised thrust vector (NED, up is -z).

        Parameters
        ----------
        dt : float
            Time step [s] (integrator).
        gains : PositionGains
        position, velocity, acceleration : (3,) NED [m], [m/s], [m/s^2]
            Estimated state; ``acceleration`` feeds the D term.
        pos_sp, vel_sp, acc_sp : (3,) NED
            Setpoints; NaN components are not controlled (see module docstring).
        """
        g = gains
        pos = np.asarray(position, dtype=float)
        vel = np.asarray(velocity, dtype=float)
        pos_sp = np.asarray(pos_sp, dtype=float)
        # _positionControl
        vel_from_pos = (pos_sp - pos) * np.asarray(g.pos_p)
        v_sp = _add_if_not_nan(np.asarray(vel_sp, dtype=float), vel_from_pos)
        vel_from_pos = _add_if_not_nan(vel_from_pos, np.zeros(3))
        v_sp[0:2] = constrain_xy(vel_from_pos[0:2], (v_sp - vel_from_pos)[0:2], g.vel_max_xy_m_s)
        v_sp[2] = min(max(v_sp[2], -g.vel_max_up_m_s), g.vel_max_down_m_s)
        # _velocityControl
        # the *_ACC gains are in m/s^2 per m/s (PX4 v1.13+); the D term acts on the error's derivative, -v_dot
        vel_err = v_sp - vel
        acc_from_vel = (vel_err * np.asarray(g.vel_p) + self.vel_int
                        - np.asarray(acceleration, dtype=float) * np.asarray(g.vel_d))
        a_sp = _add_if_not_nan(np.asarray(acc_sp, dtype=float), acc_from_vel)
        # _accelerationControl
        body_z = np.array([-a_sp[0], -a_sp[1], G])
        body_z /= np.linalg.norm(body_z)
        body_z = limit_tilt(body_z, np.array([0.0, 0.0, 1.0]), g.tilt_max_rad)
        collective = a_sp[2] * (g.hover_thrust / G) - g.hover_thrust
        collective /= float(body_z[2])
        thr_min = max(g.thrust_min, 10e-4)   # PX4 setThrustLimits: a thrust long enough to give the attitude
        collective = min(collective, -thr_min)
        thr = body_z * collective
        # vertical anti-windup: no integration while the vertical thrust is at a limit
        if (thr[2] >= -thr_min and vel_err[2] >= 0.0) or (thr[2] <= -g.thrust_max and vel_err[2] <= 0.0):
            vel_err[2] = 0.0
        # vertical priority, keeping MPC_THR_XY_MARG of horizontal thrust
        thr_xy_norm = math.hypot(thr[0], thr[1])
        allocated_xy = min(thr_xy_norm, g.thrust_xy_margin)
        thr[2] = max(thr[2], -math.sqrt(max(g.thrust_max ** 2 - allocated_xy ** 2, 0.0)))
        thr_xy_max = math.sqrt(max(g.thrust_max ** 2 - thr[2] ** 2, 0.0))
        if thr_xy_norm > thr_xy_max:
            thr[0:2] = thr[0:2] / thr_xy_norm * thr_xy_max
        # horizontal tracking anti-windup (Rundqwist 1990, as PX4), in acceleration units: the part of the
        # acceleration setpoint that the (tilt- and thrust-limited) thrust does not produce unwinds the integrator
        acc_xy_produced = thr[0:2] * (G / g.hover_thrust)
        arw = 2.0 / g.vel_p[0] if g.vel_p[0] > 0 else 0.0
        vel_err[0:2] -= arw * (a_sp[0:2] - acc_xy_produced)
        vel_err = np.where(np.isfinite(vel_err), vel_err, 0.0)
        self.vel_int += vel_err * np.asarray(g.vel_i) * dt
        # the vertical integral is limited to one g
        self.vel_int[2] = min(abs(self.vel_int[2]), G) * math.copysign(1.0, self.vel_int[2])
        self.vel_int = np.where(np.isfinite(self.vel_int), self.vel_int, 0.0)
        self.vel_sp, self.acc_sp, self.thr_sp = v_sp, a_sp, thr
        return thr
