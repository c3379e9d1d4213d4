"""Offboard setpoints of the emulated PX4: MAVLink decoding and validation, announcements. No I/O.

SET_POSITION_TARGET_LOCAL_NED, SET_ATTITUDE_TARGET and SET_ACTUATOR_CONTROL_TARGET
are decoded into frozen records; ignored fields (``type_mask``) are NaN, as
PX4's ``trajectory_setpoint`` carries them. A message that must not reach the
controllers raises :class:`SetpointRejected` with the reason.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.mavlink import output_mapping
from companion.params import VehicleParams

# SET_POSITION_TARGET_*.type_mask bits (MAVLink POSITION_TARGET_TYPEMASK)
PT_X, PT_Y, PT_Z = 1, 2, 4
PT_VX, PT_VY, PT_VZ = 8, 16, 32
PT_AX, PT_AY, PT_AZ = 64, 128, 256
PT_FORCE = 512
PT_YAW, PT_YAW_RATE = 1024, 2048
# SET_ATTITUDE_TARGET.type_mask bits (ATTITUDE_TARGET_TYPEMASK)
AT_ROLL_RATE, AT_PITCH_RATE, AT_YAW_RATE = 1, 2, 4
AT_THRUST_BODY = 32
AT_THROTTLE = 64
AT_ATTITUDE = 128

#: Largest |position| [m], |velocity| [m/s], |acceleration| [m/s^2] accepted in a setpoint.
SETPOINT_LIMITS = (1.0e4, 50.0, 50.0)
#: Window over which the offboard stream rate is judged [s] and the 2 Hz period [s].
STREAM_WINDOW_S = 1.0
STREAM_PERIOD_S = 0.5

SEV_INFO = mavlink2.MAV_SEVERITY_INFO
SEV_NOTICE = mavlink2.MAV_SEVERITY_NOTICE
SEV_WARNING = mavlink2.MAV_SEVERITY_WARNING
SEV_CRITICAL = mavlink2.MAV_SEVERITY_CRITICAL



class SetpointRejected(ValueError):
    """A setpoint message that must not reach the controllers (the reason is the message)."""


@dataclass(frozen=True)
class PositionSetpoint:
    """SET_POSITION_TARGET_LOCAL_NED, decoded. Ignored components are NaN in the arrays."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw_rad: float          # NaN: ignored
    yaw_rate_rad_s: float   # NaN: ignored
    kind: str = "position"


@dataclass(frozen=True)
class AttitudeSetpoint:
    """SET_ATTITUDE_TARGET, decoded. ``quaternion`` None: attitude ignored (rate control)."""

    quaternion: np.ndarray | None
    body_rate_rad_s: np.ndarray
    thrust: float           # normalised 0..1
    kind: str = "attitude"


@dataclass(frozen=True)
class ActuatorSetpoint:
    """SET_ACTUATOR_CONTROL_TARGET group 0, decoded into motor speeds [RPM]."""

    rpm: np.ndarray
    kind: str = "actuator"


def _finite_or_ignored(values, ignored, limit, names):
    out = np.full(3, np.nan)
    for i in range(3):
        if ignored[i]:
            continue
        v = float(values[i])
        if not math.isfinite(v):
            raise SetpointRejected(f"{names[i]} is not finite")
        if abs(v) > limit:
            raise SetpointRejected(f"{names[i]} = {v} exceeds {limit}")
        out[i] = v
    return out


def decode_position_target(msg) -> PositionSetpoint:
    """Validate and decode SET_POSITION_TARGET_LOCAL_NED.

    Only MAV_FRAME_LOCAL_NED is accepted; force setpoints are refused; any used
    (not ignored by ``type_mask``) field must be finite and within
    :data:`SETPOINT_LIMITS`. NaN in ignored fields is allowed (MAVLink's "unset").

    Raises
    ------
    SetpointRejected
    """
    if msg.coordinate_frame != mavlink2.MAV_FRAME_LOCAL_NED:
        raise SetpointRejected(f"coordinate_frame {msg.coordinate_frame} not supported (only MAV_FRAME_LOCAL_NED)")
    m = int(msg.type_mask)
    if m & PT_FORCE:
        raise SetpointRejected("force setpoints (type_mask bit 9) are not supported")
    pos = _finite_or_ignored((msg.x, msg.y, msg.z), (m & PT_X, m & PT_Y, m & PT_Z),
                             SETPOINT_LIMITS[0], ("x", "y", "z"))
    vel = _finite_or_ignored((msg.vx, msg.vy, msg.vz), (m & PT_VX, m & PT_VY, m & PT_VZ),
                             SETPOINT_LIMITS[1], ("vx", "vy", "vz"))
    acc = _finite_or_ignored((msg.afx, msg.afy, msg.afz), (m & PT_AX, m & PT_AY, m & PT_AZ),
                             SETPOINT_LIMITS[2], ("afx", "afy", "afz"))
    if np.all(np.isnan(pos)) and np.all(np.isnan(vel)) and np.all(np.isnan(acc)):
        raise SetpointRejected("type_mask ignores position, velocity and acceleration")
    yaw = math.nan
    if not m & PT_YAW:
        if not math.isfinite(msg.yaw):
            raise SetpointRejected("yaw is not finite")
        yaw = float(msg.yaw)
    yaw_rate = math.nan
    if not m & PT_YAW_RATE:
        if not math.isfinite(msg.yaw_rate) or abs(msg.yaw_rate) > 20.0:
            raise SetpointRejected("yaw_rate is not finite or exceeds 20 rad/s")
        yaw_rate = float(msg.yaw_rate)
    return PositionSetpoint(pos, vel, acc, yaw, yaw_rate)


def decode_attitude_target(msg) -> AttitudeSetpoint:
    """Validate and decode SET_ATTITUDE_TARGET (quaternion w-x-y-z body-to-NED, body rates, thrust 0..1).

    Raises
    ------
    SetpointRejected
        Non-finite used fields, a quaternion far from unit norm, thrust outside
        [0, 1], ignored thrust, or the thrust_body extension (unsupported).
    """
    m = int(msg.type_mask)
    if m & AT_THROTTLE:
        raise SetpointRejected("thrust ignored (type_mask bit 6): nothing to fly with")
    if m & AT_THRUST_BODY:
        raise SetpointRejected("thrust_body setpoints (type_mask bit 5) are not supported")
    q = None
    if not m & AT_ATTITUDE:
        qa = np.asarray(msg.q, dtype=float)
        if not np.all(np.isfinite(qa)):
            raise SetpointRejected("quaternion is not finite")
        n = float(np.linalg.norm(qa))
        if not 0.9 < n < 1.1:
            raise SetpointRejected(f"quaternion norm {n:.3f} is not 1")
        q = qa / n
    rates = np.zeros(3)
    for i, (bit, v) in enumerate(((AT_ROLL_RATE, msg.body_roll_rate), (AT_PITCH_RATE, msg.body_pitch_rate),
                                  (AT_YAW_RATE, msg.body_yaw_rate))):
        if not m & bit:
            if not math.isfinite(v) or abs(v) > 20.0:
                raise SetpointRejected("body rate is not finite or exceeds 20 rad/s")
            rates[i] = float(v)
    t = float(msg.thrust)
    if not math.isfinite(t) or not 0.0 <= t <= 1.0:
        raise SetpointRejected(f"thrust {t} outside [0, 1]")
    return AttitudeSetpoint(q, rates, t)


def decode_actuator_target(msg, vehicle: VehicleParams) -> ActuatorSetpoint:
    """Validate and decode SET_ACTUATOR_CONTROL_TARGET with the mapping of ``output_mapping``.

    Raises
    ------
    SetpointRejected
        Wrong group, non-finite controls or non-zero channels 4..7.
    """
    if msg.group_mlx != output_mapping.ACTUATOR_GROUP:
        raise SetpointRejected(f"group_mlx {msg.group_mlx} not supported (only {output_mapping.ACTUATOR_GROUP})")
    try:
        rpm = output_mapping.actuator_controls_to_rpm(list(msg.controls), vehicle)
    except ValueError as exc:
        raise SetpointRejected(str(exc)) from None
    return ActuatorSetpoint(np.asarray(rpm, dtype=float))


@dataclass
class Event:
    """Something the vehicle should announce (STATUSTEXT) or act on."""

    severity: int
    text: str
