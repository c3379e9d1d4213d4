"""Encoders of the companion's offboard commands (one per output level of ``slungload fly``).

* ``setpoint``: SET_POSITION_TARGET_LOCAL_NED (position, velocity, acceleration, yaw);
* ``attitude``: SET_ATTITUDE_TARGET (``q^Qd``, body rates ``omega^Qdf``, normalised thrust);
* ``actuator``: SET_ACTUATOR_CONTROL_TARGET (the four motor commands of
  ``companion.mavlink.output_mapping``).

A command that is not finite is never encoded (:func:`all_finite` decides); the flight
repeats the last finite one instead, re-stamped (:func:`restamp`).
"""
from __future__ import annotations

import copy

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.mavlink.output_mapping import ACTUATOR_GROUP

#: SET_POSITION_TARGET_LOCAL_NED.type_mask: use position, velocity, acceleration and yaw; ignore yaw rate.
POSITION_TARGET_TYPE_MASK = mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
#: SET_ATTITUDE_TARGET.type_mask: attitude, body rates and thrust all valid.
ATTITUDE_TARGET_TYPE_MASK = 0


def all_finite(*values) -> bool:
    """True when every value (scalars or arrays) is finite."""
    for v in values:
        if not np.all(np.isfinite(np.asarray(v, dtype=float))):
            return False
    return True


def position_target_message(mav, target, t_ms: int, position, velocity, acceleration, yaw_rad: float):
    """SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) with position, velocity, acceleration, yaw."""
    p, v, a = (np.asarray(x, dtype=float) for x in (position, velocity, acceleration))
    return mav.set_position_target_local_ned_encode(
        int(t_ms) & 0xFFFFFFFF, target[0], target[1], mavlink2.MAV_FRAME_LOCAL_NED, POSITION_TARGET_TYPE_MASK,
        float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]), float(v[2]),
        float(a[0]), float(a[1]), float(a[2]), float(yaw_rad), 0.0)


def attitude_target_message(mav, target, t_ms: int, q, body_rate, thrust_normalized: float):
    """SET_ATTITUDE_TARGET with attitude ``q`` (w, x, y, z), body rates [rad/s] and thrust in [0, 1]."""
    q = [float(x) for x in q]
    w = [float(x) for x in body_rate]
    return mav.set_attitude_target_encode(int(t_ms) & 0xFFFFFFFF, target[0], target[1],
                                          ATTITUDE_TARGET_TYPE_MASK, q, w[0], w[1], w[2],
                                          float(thrust_normalized))


def actuator_target_message(mav, target, t_us: int, controls):
    """SET_ACTUATOR_CONTROL_TARGET, group 0, the 8 ``controls``."""
    return mav.set_actuator_control_target_encode(int(t_us), ACTUATOR_GROUP, target[0], target[1],
                                                  [float(c) for c in controls])


def restamp(msg, t_ms: int):
    """A copy of command ``msg`` stamped with ``t_ms`` (``time_usec`` or ``time_boot_ms``); None stays None."""
    if msg is None:
        return None
    m = copy.copy(msg)
    if hasattr(m, "time_usec"):
        m.time_usec = int(t_ms) * 1000
    elif hasattr(m, "time_boot_ms"):
        m.time_boot_ms = int(t_ms)
    return m
