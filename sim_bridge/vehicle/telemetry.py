"""Telemetry of the simulated vehicle: one builder per MAVLink message and the per-link schedule.

Each builder ``build_<name>(v, mav)`` reads a vehicle
(:class:`sim_bridge.vehicle.context.VehicleContext`, which :class:`sim_bridge.vehicle.vehicle.SimVehicle`
satisfies: plant state, autopilot, battery, configuration) and returns the encoded message (or
a list of them); :data:`BUILDERS` maps message names to builders and is the list of every message the vehicle can send. :class:`LinkSchedule` keeps
the message intervals per link, as PX4 does (MAV_CMD_SET_MESSAGE_INTERVAL acts
on the link it arrived on).

The true payload position and velocity (evaluation only, never for control)
go out as DEBUG_VECT named :data:`PAYLOAD_POSITION_NAME` / :data:`PAYLOAD_VELOCITY_NAME`.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable, Mapping

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.frames import quat_to_euler, quat_to_rotation
from companion.mavlink import output_mapping, px4_modes

if TYPE_CHECKING:
    from sim_bridge.vehicle.context import VehicleContext

#: DEBUG_VECT names of the true payload state (evaluation only).
PAYLOAD_POSITION_NAME = "PAYLOAD_P"
PAYLOAD_VELOCITY_NAME = "PAYLOAD_V"

#: Emulated firmware version (PX4 v1.13.3 official: the last with SET_ACTUATOR_CONTROL_TARGET).
FLIGHT_SW_VERSION = (1 << 24) | (13 << 16) | (3 << 8) | 255
#: AUTOPILOT_VERSION.capabilities: PX4's set (mavlink_main.cpp, Mavlink::send_autopilot_capabilities) minus
#: what this vehicle does not offer: MAVFTP (FTP; requests get a NAK), FLIGHT_TERMINATION.
_P = mavlink2
#: MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET, bit 10, which PX4 v1.13 reports (now RESERVED3 in common.xml).
CAPABILITY_SET_ACTUATOR_TARGET = 1024
CAPABILITIES = (_P.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | _P.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | _P.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | _P.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | _P.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | _P.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | _P.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | CAPABILITY_SET_ACTUATOR_TARGET | _P.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | _P.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | _P.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)

#: Default telemetry rates [Hz] (PX4 onboard-link-like), changed by MAV_CMD_SET_MESSAGE_INTERVAL.
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 2.0,
    "EXTENDED_SYS_STATE": 2.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 1.0,
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 10.0,
    "GPS_RAW_INT": 2.0,
    "ATTITUDE": 20.0,
    "ATTITUDE_QUATERNION": 50.0,
    "ODOMETRY": 30.0,
    "HIGHRES_IMU": 50.0,
    "SERVO_OUTPUT_RAW": 10.0,
    "VFR_HUD": 4.0,
    "DEBUG_VECT": 50.0,
    "MISSION_CURRENT": 1.0,
}

#: Messages the vehicle sends only as replies or events, never as streams (SET_MESSAGE_INTERVAL: UNSUPPORTED).
EVENT_MESSAGES = ("COMMAND_ACK", "STATUSTEXT", "PARAM_VALUE", "TIMESYNC", "PING", "MESSAGE_INTERVAL",
                  "MISSION_COUNT", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ITEM_INT", "MISSION_ITEM",
                  "MISSION_ACK", "MISSION_ITEM_REACHED", "FILE_TRANSFER_PROTOCOL")

#: STATUSTEXT.text length [characters]; longer texts go out in chunks (MAVLink 2 ``id``/``chunk_seq``).
STATUSTEXT_CHUNK = 50

_MAG_NED_GAUSS = np.array([0.21, 0.015, 0.43])   # earth field near the default home
_E3 = np.array([0.0, 0.0, 1.0])


class LinkSchedule:
    """Per-link telemetry intervals and due times (PX4 keeps message intervals per link)."""

    def __init__(self, link, rates_hz: Mapping[str, float]):
        self.link = link
        self.default_rates_hz = dict(rates_hz)
        self.interval_s: dict[str, float | None] = {
            k: (1.0 / v if v > 0 else None) for k, v in rates_hz.items()}
        self.next_due: dict[str, float] = {k: 0.0 for k in rates_hz}
        #: LANDING_TARGET goes out per camera frame: 0 = every frame, > 0 = at most every so many s, None = off
        self.landing_target_interval_s: float | None = 0.0
        self.landing_target_next_s = 0.0

    def set_interval(self, name: str | None, interval_us: float, t_s: float, dt_s: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL for ``name``: -1 disables, 0 restores the default; returns MAV_RESULT.

        Every streamed message (the schedule's rates) and LANDING_TARGET (sent per camera frame; an
        interval longer than the frame period thins it out) can be set; replies and events
        (:data:`EVENT_MESSAGES`) are not streams: UNSUPPORTED, as unknown ids. Intervals are at least
        one tick ``dt_s``.
        """
        R = mavlink2
        if name == "LANDING_TARGET":
            if interval_us == -1:
                self.landing_target_interval_s = None
            elif interval_us >= 0:
                self.landing_target_interval_s = interval_us * 1e-6
                self.landing_target_next_s = t_s
            else:
                return R.MAV_RESULT_DENIED
            return R.MAV_RESULT_ACCEPTED
        if name not in self.default_rates_hz:
            return R.MAV_RESULT_UNSUPPORTED
        if not math.isfinite(interval_us):
            return R.MAV_RESULT_DENIED
        if interval_us == -1:
            self.interval_s[name] = None
        elif interval_us == 0:
            r = self.default_rates_hz[name]
            self.interval_s[name] = 1.0 / r if r > 0 else None
        elif interval_us > 0:
            self.interval_s[name] = max(interval_us * 1e-6, dt_s)
            self.next_due[name] = t_s
        else:
            return R.MAV_RESULT_DENIED
        return R.MAV_RESULT_ACCEPTED

    def interval(self, name: str | None, camera_period_s: float) -> float | None | bool:
        """Current interval [s] of ``name``; None when off; False when the vehicle cannot send it.

        LANDING_TARGET at its default (every camera frame) reports the frame period ``camera_period_s``.
        """
        if name == "LANDING_TARGET":
            iv = self.landing_target_interval_s
            return None if iv is None else max(iv, camera_period_s)
        if name not in self.default_rates_hz:
            return False
        return self.interval_s.get(name)

    def landing_target_due(self, t_s: float) -> bool:
        """True when this link takes the camera frame of ``t_s`` (advances the LANDING_TARGET schedule)."""
        iv = self.landing_target_interval_s
        if iv is None or t_s + 1e-9 < self.landing_target_next_s:
            return False
        if iv > 0:
            nd = self.landing_target_next_s + iv
            self.landing_target_next_s = nd if nd > t_s else t_s + iv
        return True

    def due(self, t_s: float, force_heartbeat: bool = False) -> list[str]:
        """Names of the messages due at ``t_s``; advances their due times."""
        out = []
        for name, iv in self.interval_s.items():
            if iv is None:
                continue
            if t_s + 1e-9 >= self.next_due[name] or (force_heartbeat and name == "HEARTBEAT"):
                out.append(name)
                nd = self.next_due[name] + iv
                self.next_due[name] = nd if nd > t_s else t_s + iv
        return out


def statustext_chunks(text: str) -> list[bytes]:
    """``text`` as ASCII in STATUSTEXT-sized chunks (at least one).

    A receiver knows the last chunk by its NUL padding (MAVLink STATUSTEXT ``chunk_seq``), so a
    multi-chunk text whose length is a multiple of 50 ends with an extra empty chunk.
    """
    data = text.encode("ascii", "replace")
    chunks = [data[i:i + STATUSTEXT_CHUNK] for i in range(0, max(len(data), 1), STATUSTEXT_CHUNK)]
    if len(chunks) > 1 and len(chunks[-1]) == STATUSTEXT_CHUNK:
        chunks.append(b"")
    return chunks


# ----------------------------------------------------------------- helpers
def boot_us(v: "VehicleContext") -> int:
    """Vehicle time since boot [us], rounded (``int()`` would truncate 2.01 s to 2009999 us)."""
    return int(round(v.time_s * 1e6))


def boot_ms(v: "VehicleContext") -> int:
    """Vehicle time since boot [ms] for ``time_boot_ms``, rounded, wrapped at 2^32."""
    return int(round(v.time_s * 1e3)) & 0xFFFFFFFF


def global_int(v: "VehicleContext", x: float, y: float, z: float) -> tuple[int, int, int]:
    """(lat 1e7 deg, lon 1e7 deg, alt mm AMSL) of a local NED point about home (PX4's projection, companion.geo)."""
    return v.geo.to_mavlink_int(float(x), float(y), float(z))


# ---------------------------------------------------------------- builders
#: POSCTL's orbit sub mode (px4_custom_mode.h PX4_CUSTOM_SUB_MODE_POSCTL_ORBIT)
POSCTL_SUB_ORBIT = 1


def heartbeat_base_mode(mode: str, armed: bool) -> int:
    """PX4's base_mode bits (``get_mavlink_navigation_mode``): CUSTOM_MODE_ENABLED always; the
    position modes add MANUAL_INPUT | STABILIZE | GUIDED, the auto modes and OFFBOARD AUTO | STABILIZE |
    GUIDED; SAFETY_ARMED when armed (HOLD: 29 disarmed, 157 armed, as the binary sends)."""
    F = mavlink2
    base = F.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (F.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    if mode in ("POSCTL",):
        base |= F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | F.MAV_MODE_FLAG_STABILIZE_ENABLED | F.MAV_MODE_FLAG_GUIDED_ENABLED
    elif mode in ("ALTCTL", "MANUAL", "STABILIZED"):
        base |= F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | F.MAV_MODE_FLAG_STABILIZE_ENABLED
    else:
        base |= F.MAV_MODE_FLAG_AUTO_ENABLED | F.MAV_MODE_FLAG_STABILIZE_ENABLED | F.MAV_MODE_FLAG_GUIDED_ENABLED
    return base


def _offboard_unarmable(v: "VehicleContext") -> bool:
    """Disarmed in OFFBOARD without a setpoint stream: PX4 (>= 1.14) checks arming for the current mode and
    this one cannot pass, so it reports MAV_STATE_UNINIT and no pre-arm bit until a stream comes or another
    mode is set (measured on v1.17 SITL after a flight: it lands, disarms and returns to the intended mode
    OFFBOARD; nav_state 14, HEARTBEAT system_status 0; in HOLD: 3, pre-arm healthy)."""
    ap = v.autopilot
    return not ap.armed and ap.mode == "OFFBOARD" and not ap.offboard_stream_ok(v.time_s)


def build_heartbeat(v: "VehicleContext", mav):
    ap = v.autopilot
    main, sub = px4_modes.mode_from_name(ap.mode)
    if ap.mode == "POSCTL" and getattr(ap, "task", "") == "orbit":
        sub = POSCTL_SUB_ORBIT
    base = heartbeat_base_mode(ap.mode, ap.armed)
    status = mavlink2.MAV_STATE_ACTIVE if ap.armed else mavlink2.MAV_STATE_STANDBY
    if not ap.armed and (not v.booted("standby") or _offboard_unarmable(v)):
        status = mavlink2.MAV_STATE_UNINIT          # PX4 while its checks have not run, or fail for the mode
    return mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, base,
                                px4_modes.encode_custom_mode(main, sub), status)


def build_sys_status(v: "VehicleContext", mav):
    S = mavlink2
    sensors = (S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
               | S.MAV_SYS_STATUS_SENSOR_3D_MAG | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
               | S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_SENSOR_VISION_POSITION
               | S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
               | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
               | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
               | S.MAV_SYS_STATUS_AHRS | S.MAV_SYS_STATUS_SENSOR_BATTERY | S.MAV_SYS_STATUS_PREARM_CHECK)
    healthy = sensors
    if not v.booted("prearm") or _offboard_unarmable(v):
        healthy &= ~S.MAV_SYS_STATUS_PREARM_CHECK
    if v.counters.plant_errors:
        healthy &= ~(S.MAV_SYS_STATUS_PREARM_CHECK | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
    b = v.battery
    return mav.sys_status_encode(sensors, sensors, healthy, 0, int(b.voltage_v * 1000),
                                 _centiamps(b.current_a), int(round(b.remaining * 100)),
                                 0, 0, 0, 0, 0, 0)


def build_extended_sys_state(v: "VehicleContext", mav):
    return mav.extended_sys_state_encode(mavlink2.MAV_VTOL_STATE_UNDEFINED, v.autopilot.landed_state)


def build_home_position(v: "VehicleContext", mav):
    if not v.booted("home"):
        return []                                   # no home yet (PX4: set once the estimator has GPS)
    lat, lon, alt = global_int(v, 0.0, 0.0, 0.0)
    return mav.home_position_encode(lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, boot_us(v))


def _centiamps(current_a: float) -> int:
    """A current in MAVLink's cA; -1 when the pack has no current sensor (PX4 SITL's simulated one)."""
    return -1 if current_a < 0 else int(min(current_a * 100, 32767))


def build_battery_status(v: "VehicleContext", mav):
    b = v.battery
    cell_mv = int(b.voltage_v / b.CELLS * 1000)
    volts = [cell_mv] * b.CELLS + [65535] * 7
    return mav.battery_status_encode(0, mavlink2.MAV_BATTERY_FUNCTION_ALL, mavlink2.MAV_BATTERY_TYPE_LIPO,
                                     32767, volts, _centiamps(b.current_a), int(b.used_mah),
                                     -1, int(round(b.remaining * 100)))


def build_local_position_ned(v: "VehicleContext", mav):
    s = v.plant.state
    r, vel = s.quad_position, s.quad_velocity
    return mav.local_position_ned_encode(boot_ms(v), float(r[0]), float(r[1]), float(r[2]),
                                         float(vel[0]), float(vel[1]), float(vel[2]))


def build_global_position_int(v: "VehicleContext", mav):
    s = v.plant.state
    r, vel = s.quad_position, s.quad_velocity
    lat, lon, alt = global_int(v, *r)
    yaw = quat_to_euler(s.quad_quaternion)[2]
    hdg = int(round(math.degrees(yaw) % 360.0 * 100)) % 36000
    return mav.global_position_int_encode(boot_ms(v), lat, lon, alt, int(round(-r[2] * 1000)),
                                          int(round(vel[0] * 100)), int(round(vel[1] * 100)),
                                          int(round(vel[2] * 100)), hdg)


def build_gps_raw_int(v: "VehicleContext", mav):
    s = v.plant.state
    lat, lon, alt = global_int(v, *s.quad_position)
    speed = int(round(float(np.hypot(*s.quad_velocity[:2])) * 100))
    fix = mavlink2.GPS_FIX_TYPE_3D_FIX if v.booted("gps") else mavlink2.GPS_FIX_TYPE_NO_FIX
    return mav.gps_raw_int_encode(boot_us(v), fix, lat, lon, alt, 80, 120, speed, 65535, 12)


def build_attitude(v: "VehicleContext", mav):
    s = v.plant.state
    roll, pitch, yaw = quat_to_euler(s.quad_quaternion)
    w = s.quad_body_rate
    return mav.attitude_encode(boot_ms(v), float(roll), float(pitch), float(yaw),
                               float(w[0]), float(w[1]), float(w[2]))


def build_attitude_quaternion(v: "VehicleContext", mav):
    s = v.plant.state
    q, w = s.quad_quaternion, s.quad_body_rate
    return mav.attitude_quaternion_encode(boot_ms(v), float(q[0]), float(q[1]), float(q[2]),
                                          float(q[3]), float(w[0]), float(w[1]), float(w[2]))


def build_odometry(v: "VehicleContext", mav):
    s = v.plant.state
    r, q, w = s.quad_position, s.quad_quaternion, s.quad_body_rate
    v_body = quat_to_rotation(q).T @ np.asarray(s.quad_velocity)   # child frame: body FRD
    cov = [math.nan] + [0.0] * 20       # MAVLink: NaN in the first element = covariance unknown
    return mav.odometry_encode(boot_us(v), mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
                               float(r[0]), float(r[1]), float(r[2]), [float(c) for c in q],
                               float(v_body[0]), float(v_body[1]), float(v_body[2]),
                               float(w[0]), float(w[1]), float(w[2]), cov, cov, 0,
                               mavlink2.MAV_ESTIMATOR_TYPE_UNKNOWN, 100)


def build_highres_imu(v: "VehicleContext", mav):
    s = v.plant.state
    R = quat_to_rotation(s.quad_quaternion)
    g = v.vehicle.gravity_m_s2
    f = R.T @ (v.accel_m_s2 - g * _E3)           # specific force, body FRD [m/s^2]
    w = s.quad_body_rate
    mag = R.T @ _MAG_NED_GAUSS
    h = v.config.home[2] - float(s.quad_position[2])
    p_hpa = 1013.25 * (1.0 - 2.25577e-5 * h) ** 5.25588
    return mav.highres_imu_encode(boot_us(v), float(f[0]), float(f[1]), float(f[2]),
                                  float(w[0]), float(w[1]), float(w[2]), float(mag[0]), float(mag[1]),
                                  float(mag[2]), float(p_hpa), 0.0, float(h), 20.0, 0x1FFF)


def build_servo_output_raw(v: "VehicleContext", mav):
    veh = v.vehicle
    if v.autopilot.armed:
        pwm = np.clip(output_mapping.rpm_to_pwm_us(v.rpm_cmd, veh), veh.pwm_min_us, veh.pwm_max_us)
        pwm = [int(round(x)) for x in pwm]
    else:
        pwm = [int(veh.pwm_min_us)] * 4
    return mav.servo_output_raw_encode(boot_us(v) & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)


def build_vfr_hud(v: "VehicleContext", mav):
    s = v.plant.state
    vel = s.quad_velocity
    yaw = quat_to_euler(s.quad_quaternion)[2]
    thr = output_mapping.thrust_N_to_normalized(float(np.sum(v.vehicle.k_t_N_per_rpm2 * v.rpm_cmd ** 2)), v.vehicle)
    return mav.vfr_hud_encode(float(np.hypot(vel[0], vel[1])), float(np.hypot(vel[0], vel[1])),
                              int(math.degrees(yaw) % 360), int(round(thr * 100)),
                              float(v.config.home[2] - s.quad_position[2]), float(-vel[2]))


def build_debug_vect(v: "VehicleContext", mav):
    s = v.plant.state
    tu = boot_us(v)
    rp, vp = s.payload_position, s.payload_velocity
    return [mav.debug_vect_encode(PAYLOAD_POSITION_NAME.encode(), tu, float(rp[0]), float(rp[1]), float(rp[2])),
            mav.debug_vect_encode(PAYLOAD_VELOCITY_NAME.encode(), tu, float(vp[0]), float(vp[1]), float(vp[2]))]


def build_autopilot_version(v: "VehicleContext", mav):
    return mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                        0, 0, 0x534C474C4F414400 + v.config.system_id)


def build_mission_current(v: "VehicleContext", mav):
    """MISSION_CURRENT as PX4 sends it: seq, total (UINT16_MAX without a mission) and the mission state."""
    n = len(v.missions.plans[0])
    seq = min(v.autopilot.mission_current_seq, max(n - 1, 0))
    if n == 0:
        state = mavlink2.MISSION_STATE_NO_MISSION
    elif v.autopilot.mission.finished:
        state = mavlink2.MISSION_STATE_COMPLETE
    elif v.autopilot.mode == "MISSION":
        state = mavlink2.MISSION_STATE_ACTIVE
    else:
        state = mavlink2.MISSION_STATE_NOT_STARTED if seq == 0 else mavlink2.MISSION_STATE_PAUSED
    return mav.mission_current_encode(seq, n if n > 0 else 65535, state)


#: Every message the vehicle can send on request, by MAVLink name.
BUILDERS: dict[str, Callable[["VehicleContext", object], object]] = {
    "HEARTBEAT": build_heartbeat,
    "SYS_STATUS": build_sys_status,
    "EXTENDED_SYS_STATE": build_extended_sys_state,
    "HOME_POSITION": build_home_position,
    "BATTERY_STATUS": build_battery_status,
    "LOCAL_POSITION_NED": build_local_position_ned,
    "GLOBAL_POSITION_INT": build_global_position_int,
    "GPS_RAW_INT": build_gps_raw_int,
    "ATTITUDE": build_attitude,
    "ATTITUDE_QUATERNION": build_attitude_quaternion,
    "ODOMETRY": build_odometry,
    "HIGHRES_IMU": build_highres_imu,
    "SERVO_OUTPUT_RAW": build_servo_output_raw,
    "VFR_HUD": build_vfr_hud,
    "DEBUG_VECT": build_debug_vect,
    "AUTOPILOT_VERSION": build_autopilot_version,
    "MISSION_CURRENT": build_mission_current,
}


def msg_name(msg_id: float) -> str | None:
    """MAVLink message name of a (float) message id, None if unknown or not finite."""
    if not math.isfinite(msg_id):
        return None
    cls = mavlink2.mavlink_map.get(int(msg_id))
    return cls.msgname if cls is not None else None
