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
from companion.errors import SlungloadError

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

#: (kept for old callers) PX4 accepts setpoints of any size and limits them by MPC_*
SETPOINT_LIMITS = (math.inf, math.inf, math.inf)
#: Window over which the offboard stream rate is judged [s] and the 2 Hz period [s].
STREAM_WINDOW_S = 1.0
STREAM_PERIOD_S = 0.5

SEV_INFO = mavlink2.MAV_SEVERITY_INFO
SEV_NOTICE = mavlink2.MAV_SEVERITY_NOTICE
SEV_WARNING = mavlink2.MAV_SEVERITY_WARNING
SEV_CRITICAL = mavlink2.MAV_SEVERITY_CRITICAL



class SetpointRejected(SlungloadError, ValueError):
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


def _used(values, ignored) -> np.ndarray:
    """PX4's ``trajectory_setpoint`` fields: the value where used, NaN where ignored; a non-finite used
    value is NaN too ("not controlled", as PX4's PositionControl reads it)."""
    out = np.full(3, np.nan)
    for i in range(3):
        v = float(values[i])
        if not ignored[i] and math.isfinite(v):
            out[i] = v
    return out


#: frames PX4's receiver takes for SET_POSITION_TARGET_LOCAL_NED
POSITION_FRAMES = (mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_OFFSET_NED,
                   mavlink2.MAV_FRAME_BODY_NED, mavlink2.MAV_FRAME_BODY_OFFSET_NED)


def position_setpoint_valid(sp: "PositionSetpoint") -> bool:
    """PX4's ``PositionControl::_inputValid``: every axis has a position, velocity or acceleration, and
    x and y come in pairs (position, velocity and acceleration each). Invalid: "stop and wait"."""
    p, v, a = (np.isfinite(x) for x in (sp.position, sp.velocity, sp.acceleration))
    every_axis = bool(np.all(p | v | a))
    return every_axis and p[0] == p[1] and v[0] == v[1] and a[0] == a[1]


def decode_position_target(msg, yaw_rad: float = 0.0, position=(0.0, 0.0, 0.0)) -> PositionSetpoint:
    """Decode SET_POSITION_TARGET_LOCAL_NED as PX4's ``mavlink_receiver`` does.

    Frames: MAV_FRAME_LOCAL_NED; LOCAL_OFFSET_NED (position relative to the current one); BODY_NED and
    BODY_OFFSET_NED (velocity and acceleration rotated by the current heading ``yaw_rad``, a position
    relative to the current one in the heading-rotated frame: MAVSDK's ``set_velocity_body``). Fields
    the type_mask ignores, and used fields that are not finite, are NaN ("not controlled"); large values
    pass (the controllers limit them by MPC_*). Whether the result can be flown is
    :func:`position_setpoint_valid` (PX4 holds, "stop and wait", when not).

    Raises
    ------
    SetpointRejected
        Another frame, or force setpoints (type_mask bit 9; PX4 does not fly forces either).
    """
    frame = int(msg.coordinate_frame)
    if frame not in POSITION_FRAMES:
        raise SetpointRejected(f"coordinate_frame {frame} not supported")
    m = int(msg.type_mask)
    if m & PT_FORCE:
        raise SetpointRejected("force setpoints (type_mask bit 9) are not supported")
    pos = _used((msg.x, msg.y, msg.z), (m & PT_X, m & PT_Y, m & PT_Z))
    vel = _used((msg.vx, msg.vy, msg.vz), (m & PT_VX, m & PT_VY, m & PT_VZ))
    acc = _used((msg.afx, msg.afy, msg.afz), (m & PT_AX, m & PT_AY, m & PT_AZ))
    if frame in (mavlink2.MAV_FRAME_BODY_NED, mavlink2.MAV_FRAME_BODY_OFFSET_NED):
        c, s_ = math.cos(yaw_rad), math.sin(yaw_rad)
        rot = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        vel, acc, pos = rot @ vel, rot @ acc, rot @ pos
    if frame != mavlink2.MAV_FRAME_LOCAL_NED:
        pos = pos + np.asarray(position, dtype=float)
    yaw = float(msg.yaw) if not m & PT_YAW and math.isfinite(msg.yaw) else math.nan
    yaw_rate = float(msg.yaw_rate) if not m & PT_YAW_RATE and math.isfinite(msg.yaw_rate) else math.nan
    return PositionSetpoint(pos, vel, acc, yaw, yaw_rate)


def decode_attitude_target(msg) -> AttitudeSetpoint:
    """Decode SET_ATTITUDE_TARGET as PX4's receiver does (quaternion w-x-y-z body-to-NED, body rates, thrust).

    Attitude used: attitude control (a used body yaw rate is the yaw feed-forward); attitude ignored
    and all three body rates used: rate control; otherwise PX4 publishes nothing (e.g. type_mask 0x83)
    and the message is ignored. Thrust: ``thrust`` (collective, 0..1) or, with the THRUST_BODY bit, the
    collective ``-thrust_body[2]``; clipped to [0, 1] as PX4's allocation saturates.

    Raises
    ------
    SetpointRejected
        Nothing to fly (attitude and rates ignored, or thrust ignored), a non-finite used field, or a
        quaternion far from unit norm.
    """
    m = int(msg.type_mask)
    if m & AT_THROTTLE and not m & AT_THRUST_BODY:
        raise SetpointRejected("thrust ignored (type_mask bit 6): nothing to fly with")
    rates_used = not m & (AT_ROLL_RATE | AT_PITCH_RATE | AT_YAW_RATE)
    q = None
    if not m & AT_ATTITUDE:
        qa = np.asarray(msg.q, dtype=float)
        if not np.all(np.isfinite(qa)):
            raise SetpointRejected("quaternion is not finite")
        n = float(np.linalg.norm(qa))
        if not 0.9 < n < 1.1:
            raise SetpointRejected(f"quaternion norm {n:.3f} is not 1")
        q = qa / n
    elif not rates_used:
        raise SetpointRejected("attitude ignored and not all body rates given: PX4 publishes no setpoint")
    rates = np.zeros(3)
    for i, (bit, v) in enumerate(((AT_ROLL_RATE, msg.body_roll_rate), (AT_PITCH_RATE, msg.body_pitch_rate),
                                  (AT_YAW_RATE, msg.body_yaw_rate))):
        if not m & bit:
            if not math.isfinite(v):
                raise SetpointRejected("body rate is not finite")
            rates[i] = float(v)
    if q is not None and m & (AT_ROLL_RATE | AT_PITCH_RATE):
        rates[0:2] = 0.0
    if m & AT_THRUST_BODY:
        tb = list(getattr(msg, "thrust_body", (0.0, 0.0, 0.0)) or (0.0, 0.0, 0.0))
        t = -float(tb[2]) if len(tb) == 3 else math.nan
    else:
        t = float(msg.thrust)
    if not math.isfinite(t):
        raise SetpointRejected(f"thrust {t} is not finite")
    return AttitudeSetpoint(q, rates, min(max(t, 0.0), 1.0))


#: SET_ACTUATOR_CONTROL_TARGET personalities: "motors" (group 0 = motor i, a passthrough mixer; the
#: default), "mixer" (group 0 = PX4 v1.13's mixer input roll, pitch, yaw, thrust, mixed like its
#: multirotor mixer), "refuse" (a v1.13 build with lockstep: PX4 drops the message)
ACTUATOR_INPUTS = ("motors", "mixer", "refuse")
LOCKSTEP_REFUSAL = "SET_ACTUATOR_CONTROL_TARGET not supported with lockstep enabled"


def decode_actuator_mixer_input(msg, vehicle: VehicleParams, mix) -> ActuatorSetpoint:
    """Group 0 as PX4 v1.13 reads it: controls[0..2] roll, pitch, yaw in [-1, 1], controls[3] thrust in
    [0, 1], mixed by PX4's normalised multirotor mix ``mix`` (``output_mapping.px4_mix``: out = M c,
    saturated to [0, 1]) into motor outputs, PWM 1000 + 1000 out, RPM by eq. (5.13) inverted.

    Raises
    ------
    SetpointRejected
        Wrong group or non-finite controls.
    """
    if msg.group_mlx != output_mapping.ACTUATOR_GROUP:
        raise SetpointRejected(f"group_mlx {msg.group_mlx} not supported (only {output_mapping.ACTUATOR_GROUP})")
    c = np.asarray(list(msg.controls), dtype=float)
    if c.shape != (8,) or not np.all(np.isfinite(c)):
        raise SetpointRejected("controls must be 8 finite numbers")
    c[:3] = np.clip(c[:3], -1.0, 1.0)
    c[3] = min(max(c[3], 0.0), 1.0)
    out = output_mapping.mixer_controls_to_motor_outputs(c, mix)
    pwm = vehicle.pwm_min_us + (vehicle.pwm_max_us - vehicle.pwm_min_us) * out
    return ActuatorSetpoint(np.asarray(output_mapping.pwm_us_to_rpm(pwm, vehicle), dtype=float))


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
