"""Stick input (MANUAL_CONTROL) and the setpoints PX4 v1.17's POSCTL flies from it. No I/O.

PX4's chain, read in its source and measured on the SITL binary (tests/support/differential ``posctl_sticks``):

* mavlink receiver: MANUAL_CONTROL x -> pitch, y -> roll, r -> yaw (each / 1000), z (0..1000) ->
  throttle ``z / 500 - 1``; taken when COM_RC_IN_MODE accepts a joystick (1, 2, 3; SITL's is 1);
* ``Sticks``: each axis through ``expo_deadzone`` (MAN_DEADZONE, a fixed expo of 0.6);
* POSCTL is MPC_POS_MODE 4, ``FlightTaskManualAcceleration``: horizontally
  ``StickAccelerationXY`` (the stick sets an acceleration of 2 x MPC_ACC_HOR, a drag of
  2 x MPC_ACC_HOR / MPC_VEL_MANUAL caps the speed at stick x MPC_VEL_MANUAL and brakes, boosted
  after the stick is released; jerk MPC_JERK_MAX; the position is locked once the velocity
  setpoint is zero), vertically ``ManualAltitudeSmoothVel`` (stick x MPC_Z_VEL_MAX_UP / _DN,
  acceleration MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX, jerk MPC_JERK_MAX; the altitude is locked with
  the stick centred below MPC_HOLD_MAX_Z), heading ``StickYaw`` (yaw stick x MPC_MAN_Y_MAX deg/s,
  first order MPC_MAN_Y_TAU; the heading is held with the stick centred).

Measured on the binary, half forward stick (x = 500) for 4 s from a hover: 5.45 m north, stopped
1.1 m later; throttle stick 800 for 3 s: 2.8 m up.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: PX4's fixed stick expo (Sticks.hpp, v1.15 on: the MPC_*_MAN_EXPO parameters are gone)
STICK_EXPO = 0.6
#: COM_RC_IN_MODE values under which PX4 takes MAVLink MANUAL_CONTROL
JOYSTICK_MODES = (1, 2, 3)
_EPS = 1.2e-7            # PX4's FLT_EPSILON tests on squared norms


def expo_deadzone(value: float, expo: float, deadzone: float) -> float:
    """PX4's ``math::expo_deadzone``: the deadzone removed and rescaled, then ``(1 - e) v + e v^3``."""
    v = max(-1.0, min(1.0, value))
    dz = max(0.0, min(0.99, deadzone))
    v = 0.0 if abs(v) <= dz else (v - math.copysign(dz, v)) / (1.0 - dz)
    e = max(0.0, min(1.0, expo))
    return (1.0 - e) * v + e * v ** 3


@dataclass(frozen=True)
class StickInput:
    """One MANUAL_CONTROL in PX4's units: pitch (forward +), roll (right +), throttle (-1..1, up +),
    yaw (clockwise +), received at ``t_s`` (vehicle time)."""

    pitch: float
    roll: float
    throttle: float
    yaw: float
    t_s: float

    @classmethod
    def from_manual_control(cls, x: int, y: int, z: int, r: int, t_s: float) -> "StickInput":
        clip = lambda v: max(-1.0, min(1.0, v))   # noqa: E731
        return cls(clip(x / 1000.0), clip(y / 1000.0), clip(z / 500.0 - 1.0), clip(r / 1000.0), t_s)


class ManualPosition:
    """POSCTL's setpoints from the sticks (module docstring); :meth:`reset` on entering the mode."""

    def __init__(self):
        self.reset(np.zeros(3), np.zeros(3), 0.0)

    def reset(self, position: np.ndarray, velocity: np.ndarray, yaw_rad: float) -> None:
        self._vel_xy = np.array(velocity[0:2], dtype=float)
        self._acc_xy = np.zeros(2)
        self._acc_prev = np.zeros(2)
        self._pos_xy = np.full(2, np.nan)
        self._brake_boost = 1.0
        self._vz = float(velocity[2])
        self._az = 0.0
        self._z_lock = math.nan
        self._yaw_lock = yaw_rad
        self._yawspeed = 0.0

    def update(self, dt: float, sticks: StickInput, position: np.ndarray, velocity: np.ndarray,
               yaw_rad: float, params) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        """(position, velocity, acceleration, yaw, yawspeed) setpoints; NaN where not controlled."""
        dz = params["MAN_DEADZONE"]
        stick_xy = np.array([expo_deadzone(sticks.pitch, STICK_EXPO, dz), expo_deadzone(sticks.roll, STICK_EXPO, dz)])
        stick_z = expo_deadzone(sticks.throttle, STICK_EXPO, dz)
        stick_yaw = expo_deadzone(sticks.yaw, STICK_EXPO, dz)
        yaw_sp, yawspeed = self._yaw(dt, stick_yaw, yaw_rad, params)
        pos_xy, vel_xy, acc_xy = self._horizontal(dt, stick_xy, yaw_rad, np.asarray(position)[0:2], params)
        pz, vz, az = self._vertical(dt, stick_z, float(position[2]), float(velocity[2]), params)
        return (np.array([pos_xy[0], pos_xy[1], pz]), np.array([vel_xy[0], vel_xy[1], vz]),
                np.array([acc_xy[0], acc_xy[1], az]), yaw_sp, yawspeed)

    # ------------------------------------------------------------------ axes
    def _horizontal(self, dt, stick_xy, yaw_rad, pos_xy, params):
        """PX4's StickAccelerationXY::generateSetpoints (without collision prevention)."""
        vel_max = params["MPC_VEL_MANUAL"]
        acc_scale = 2.0 * params["MPC_ACC_HOR"]          # "because of drag the average acceleration is half"
        n = float(np.hypot(*stick_xy))
        if n > 1.0:
            stick_xy = stick_xy / n                       # limitStickUnitLengthXY
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)       # rotateIntoHeadingFrameXY
        stick_ne = np.array([c * stick_xy[0] - s * stick_xy[1], s * stick_xy[0] + c * stick_xy[1]])
        acc = stick_ne * acc_scale
        drag = self._drag(dt, acc_scale / vel_max, stick_ne, vel_max)
        if ((float(acc @ acc) < _EPS or np.any(np.sign(self._acc_prev) != np.sign(acc)))
                and float(self._vel_xy @ self._vel_xy) < float(drag @ drag) * dt * dt):
            drag = np.zeros(2)
            self._vel_xy = np.zeros(2)
        acc = acc - drag
        acc = self._jerk_limit(dt, acc, params["MPC_JERK_MAX"])
        tilt_acc = math.tan(math.radians(params["MPC_TILTMAX_AIR"])) * 9.80665
        a = float(np.hypot(*acc))
        if a > tilt_acc:
            acc = acc * tilt_acc / a
        self._vel_xy = self._vel_xy + acc * dt
        moving = float(self._vel_xy @ self._vel_xy) > _EPS
        if not moving and not np.all(np.isfinite(self._pos_xy)):
            self._pos_xy = np.array(pos_xy, dtype=float)  # lock the position
        if moving:
            self._pos_xy = np.full(2, np.nan)
        self._acc_prev = acc
        self._acc_xy = acc
        return self._pos_xy.copy(), self._vel_xy.copy(), acc.copy()

    def _drag(self, dt, coefficient, stick_ne, vel_max):
        """PX4's calculateDrag: the brake boost (first order, 0.8 s) after the stick is released, and a
        square-root drag below 1 m/s while braking so that the vehicle really stops."""
        target = max(2.0, math.sqrt(vel_max)) if float(stick_ne @ stick_ne) < _EPS else 1.0
        alpha = dt / (dt + 0.8)
        self._brake_boost += alpha * (target - self._brake_boost)
        k = coefficient * self._brake_boost
        speed = float(np.hypot(*self._vel_xy))
        unit = self._vel_xy / speed if speed > 1e-9 else np.zeros(2)
        boosted = unit * (math.sqrt(speed) if speed < 1.0 else speed)
        brake = min(max(self._brake_boost - 1.0, 0.0), 1.0)
        return k * (brake * boosted + (1.0 - brake) * self._vel_xy)

    def _jerk_limit(self, dt, acc, jerk_max):
        step = acc - self._acc_prev
        norm = float(np.hypot(*step))
        if norm < 1e-12:
            return acc
        limit = np.abs(step / norm) * jerk_max * dt
        return self._acc_prev + np.clip(step, -limit, limit)

    def _vertical(self, dt, stick_z, z, vz, params):
        """ManualAltitudeSmoothVel: a jerk- and acceleration-limited climb rate, the altitude locked when
        the stick is centred and the vehicle slower than MPC_HOLD_MAX_Z."""
        target = -stick_z * (params["MPC_Z_VEL_MAX_UP"] if stick_z > 0 else params["MPC_Z_VEL_MAX_DN"])
        acc_max = params["MPC_ACC_UP_MAX"] if target < self._vz else params["MPC_ACC_DOWN_MAX"]
        jerk = params["MPC_JERK_MAX"]
        # accelerate towards the target rate, braking in time (a = sqrt(2 j |dv|) at most)
        dv = target - self._vz
        a_want = math.copysign(min(acc_max, math.sqrt(2.0 * jerk * abs(dv))), dv) if abs(dv) > 1e-9 else 0.0
        self._az += max(-jerk * dt, min(jerk * dt, a_want - self._az))
        new_vz = self._vz + self._az * dt
        if (target - new_vz) * dv < 0:                     # do not overshoot the target rate
            new_vz, self._az = target, 0.0
        self._vz = new_vz
        if stick_z == 0.0 and abs(vz) < params["MPC_HOLD_MAX_Z"]:
            if not math.isfinite(self._z_lock):
                self._z_lock = z
            return self._z_lock, 0.0, math.nan
        self._z_lock = math.nan
        return math.nan, self._vz, self._az

    def _yaw(self, dt, stick_yaw, yaw_rad, params):
        """StickYaw: the yaw rate MPC_MAN_Y_MAX x stick through a first order MPC_MAN_Y_TAU; heading held
        when the stick is centred."""
        want = stick_yaw * math.radians(params["MPC_MAN_Y_MAX"])
        tau = max(params["MPC_MAN_Y_TAU"], 1e-3)
        self._yawspeed += dt / (dt + tau) * (want - self._yawspeed)
        if stick_yaw == 0.0 and abs(self._yawspeed) < math.radians(1.0):
            self._yawspeed = 0.0
            if not math.isfinite(self._yaw_lock):
                self._yaw_lock = yaw_rad
            return self._yaw_lock, 0.0
        self._yaw_lock = math.nan
        return math.nan, self._yawspeed
