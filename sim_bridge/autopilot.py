"""The emulated PX4 multicopter autopilot: modes, offboard rules, setpoints and inner loops.

Pure logic, no I/O: :class:`EmulatedAutopilot` is told the time and the plant
state each control tick and returns the four motor commands; the MAVLink side
(``sim_bridge.vehicle``) turns messages into calls of its methods.

What it emulates (PX4 user guide, "Offboard mode"; px4_custom_mode.h)
---------------------------------------------------------------------
* Modes: HOLD (AUTO.LOITER), POSCTL (holds position: there are no sticks),
  TAKEOFF (AUTO.TAKEOFF), LAND (AUTO.LAND), OFFBOARD.
* OFFBOARD is entered only while the setpoint stream is valid: at least two
  setpoints during the last second and the newest younger than
  min(0.5 s, COM_OF_LOSS_T), i.e. a stream of >= 2 Hz. In OFFBOARD, when the
  newest setpoint becomes older than COM_OF_LOSS_T the vehicle switches to
  the COM_OBL_RC_ACT action (HOLD by default, LAND or POSCTL) and says so.
* Position modes and position setpoints run Controller A of thesis ch. 3
  (sec. 3.4.2: k^oscil = 0, the payload is ignored, as PX4's own position
  controller ignores it) with the setpoint as reference (jerk, snap zero).
  Its model scale is Table 3.2's 0.9 (sec. 3.4.3): the emulated autopilot does
  not know the vehicle exactly either.
* Attitude setpoints run the attitude PID of eqs. (3.42)-(3.45) with the
  SET_ATTITUDE_TARGET thrust mapped by ``companion.mavlink.output_mapping``
  and allocation/saturation of eq. (3.48).
* Actuator setpoints are mapped to RPM by ``output_mapping`` (PWM via eq. (5.13)).
* LAND descends at MPC_LAND_SPEED; when the payload reaches the ground plane
  (NED z >= ``ground_z_m``) the vehicle is landed and disarms. There is no
  contact model: the plant is frozen while landed.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.control.allocation import Allocator
from companion.control.attitude import AttitudePID
from companion.control.gains import ControllerGains
from companion.control.geometric import GeometricController
from companion.control.interface import Reference
from companion.frames import quat_to_euler, quat_to_rows
from companion.mavlink import output_mapping
from companion.params import VehicleParams
from sim_bridge.params_px4 import OFFBOARD_LOSS_ACTIONS, ParamStore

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

POSITION_MODES = ("HOLD", "POSCTL", "TAKEOFF", "LAND")
SUPPORTED_MODES = POSITION_MODES + ("OFFBOARD",)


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


@dataclass
class _Hold:
    position: np.ndarray
    yaw_rad: float


class EmulatedAutopilot:
    """PX4-like mode logic and inner loops around the project's controllers.

    Parameters
    ----------
    vehicle : VehicleParams
    params : ParamStore
    gains : ControllerGains, optional
        Table 3.2 if None.
    rate_hz : float
        Control rate [Hz] (the thesis runs 100 Hz on the PixRacer, sec. 5.5).
    ground_z_m : float
        NED z of the ground plane [m] (home is at z = 0).

    Attributes
    ----------
    mode : str  ("HOLD", "POSCTL", "TAKEOFF", "LAND", "OFFBOARD")
    armed, landed : bool
    counters : dict  (setpoints_accepted, setpoints_rejected, failsafes, ...)
    """

    def __init__(self, vehicle: VehicleParams, params: ParamStore, gains: ControllerGains | None = None,
                 rate_hz: float = 100.0, ground_z_m: float = 0.0):
        self.vehicle = vehicle
        self.params = params
        self.gains = gains if gains is not None else ControllerGains()
        self.rate_hz = float(rate_hz)
        self.ground_z_m = float(ground_z_m)
        self.position_controller = GeometricController(vehicle, self.gains, variant="A",
                                                       model_scale=self.gains.model_scale, rate_hz=rate_hz)
        scale = self.gains.model_scale
        self.attitude_pid = AttitudePID(self.gains, tuple(scale * j for j in vehicle.quad_inertia_kg_m2))
        self.allocator = Allocator(vehicle)
        self.mode = "HOLD"
        self.armed = True
        self.landed = False
        self.mode_entered_s = 0.0
        self.setpoint = None
        self.setpoint_time_s = -math.inf
        self._sp_times: deque[float] = deque(maxlen=64)
        self._hold: _Hold | None = None
        self._land_start_z = 0.0
        self._takeoff_target_z = 0.0
        self._yaw_ref = 0.0
        self._path = "position"
        self._t_prev: float | None = None
        self.last_output: dict = {}
        self.counters = {"setpoints_accepted": 0, "setpoints_rejected": 0, "failsafes": 0}
        self.takeoff_from_ground = False   # set when a landed vehicle lifts off; the vehicle clears it

    # ------------------------------------------------------------------ state
    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        if self.landed:
            return mavlink2.MAV_LANDED_STATE_ON_GROUND
        if self.mode == "LAND":
            return mavlink2.MAV_LANDED_STATE_LANDING
        if self.mode == "TAKEOFF":
            return mavlink2.MAV_LANDED_STATE_TAKEOFF
        return mavlink2.MAV_LANDED_STATE_IN_AIR

    def reset(self, t_s: float, state, armed: bool = True) -> None:
        """Start (or restart) airborne in HOLD at the plant's current position."""
        self.armed = armed
        self.landed = False
        self.setpoint = None
        self.setpoint_time_s = -math.inf
        self._sp_times.clear()
        self.position_controller.reset()
        self.attitude_pid.reset()
        self._enter("HOLD", t_s, state)

    def _enter(self, mode: str, t_s: float, state) -> None:
        r = np.asarray(state.quad_position, dtype=float)
        yaw = float(quat_to_euler(state.quad_quaternion)[2])
        self._hold = _Hold(r.copy(), yaw)
        self._yaw_ref = yaw
        if mode == "LAND":
            self._land_start_z = float(r[2])
        self.mode = mode
        self.mode_entered_s = t_s

    # -------------------------------------------------------------- setpoints
    def accept_setpoint(self, t_s: float, setpoint) -> None:
        """Store a decoded setpoint received at time ``t_s`` (it also feeds the stream check)."""
        self.setpoint = setpoint
        self.setpoint_time_s = t_s
        self._sp_times.append(t_s)
        self.counters["setpoints_accepted"] += 1

    def reject_setpoint(self) -> None:
        self.counters["setpoints_rejected"] += 1

    def offboard_stream_ok(self, t_s: float) -> bool:
        """True while setpoints arrive at >= 2 Hz and fresher than COM_OF_LOSS_T (see module docstring)."""
        if self.setpoint is None:
            return False
        age = t_s - self.setpoint_time_s
        if age > min(STREAM_PERIOD_S, self.params["COM_OF_LOSS_T"]) or age < -1e-9:
            return False
        recent = sum(1 for s in self._sp_times if t_s - s <= STREAM_WINDOW_S)
        return recent >= 2

    # --------------------------------------------------------------- commands
    def request_mode(self, mode: str, t_s: float, state) -> tuple[int, str]:
        """Switch mode if allowed; returns (MAV_RESULT, explanation)."""
        if mode not in SUPPORTED_MODES:
            return mavlink2.MAV_RESULT_DENIED, f"mode {mode} not supported by this vehicle"
        if mode == self.mode:
            return mavlink2.MAV_RESULT_ACCEPTED, ""
        if mode == "OFFBOARD":
            if not self.offboard_stream_ok(t_s):
                return mavlink2.MAV_RESULT_DENIED, "Switching to Offboard is currently not possible: no offboard signal"
            if not self.armed and self.landed:
                return mavlink2.MAV_RESULT_DENIED, "Offboard denied: disarmed on the ground"
        if self.landed and mode in ("HOLD", "POSCTL", "LAND"):
            self.mode = mode
            self.mode_entered_s = t_s
            return mavlink2.MAV_RESULT_ACCEPTED, ""
        if mode == "TAKEOFF":
            return self.takeoff(math.nan, t_s, state)
        self._enter(mode, t_s, state)
        if mode == "OFFBOARD" and self.landed and self.armed:
            self._lift_off()
        return mavlink2.MAV_RESULT_ACCEPTED, ""

    def arm(self, arm: bool, force: bool, t_s: float, state) -> tuple[int, str]:
        """MAV_CMD_COMPONENT_ARM_DISARM. Arming an armed vehicle is accepted; disarming in air needs force."""
        if arm:
            self.armed = True
            return mavlink2.MAV_RESULT_ACCEPTED, ""
        if not self.armed:
            return mavlink2.MAV_RESULT_ACCEPTED, ""
        if not self.landed and not force:
            return mavlink2.MAV_RESULT_DENIED, "Disarming denied: not landed"
        self.armed = False
        return mavlink2.MAV_RESULT_ACCEPTED, "Disarmed" + ("" if self.landed else " in air (forced)")

    def takeoff(self, altitude_above_home_m: float, t_s: float, state) -> tuple[int, str]:
        """MAV_CMD_NAV_TAKEOFF: climb to the altitude (NaN: MIS_TAKEOFF_ALT) at MPC_TKO_SPEED, then HOLD."""
        if not self.armed:
            return mavlink2.MAV_RESULT_DENIED, "Takeoff denied: disarmed"
        alt = altitude_above_home_m if math.isfinite(altitude_above_home_m) else self.params["MIS_TAKEOFF_ALT"]
        if not 0.0 < alt < 1000.0:
            return mavlink2.MAV_RESULT_DENIED, f"Takeoff denied: altitude {alt} m"
        was_landed = self.landed
        self._enter("TAKEOFF", t_s, state)
        self._takeoff_target_z = min(self.ground_z_m - alt, float(state.quad_position[2]))
        if was_landed:
            self._lift_off()
        return mavlink2.MAV_RESULT_ACCEPTED, ""

    def land(self, t_s: float, state) -> tuple[int, str]:
        """MAV_CMD_NAV_LAND: descend at MPC_LAND_SPEED until the payload reaches the ground."""
        if self.landed:
            return mavlink2.MAV_RESULT_ACCEPTED, ""
        self._enter("LAND", t_s, state)
        return mavlink2.MAV_RESULT_ACCEPTED, ""

    def _lift_off(self) -> None:
        self.landed = False
        self.takeoff_from_ground = True
        self.position_controller.reset()
        self.attitude_pid.reset()

    # ------------------------------------------------------------------- loop
    def update(self, t_s: float, state) -> tuple[np.ndarray, list[Event]]:
        """One control tick: mode logic, failsafes, landing detection and motor commands.

        Parameters
        ----------
        t_s : float
            Vehicle time [s].
        state : PlantState-like
            True plant state (quad_position, quad_velocity, quad_quaternion,
            quad_body_rate, payload_position).

        Returns
        -------
        rpm : ndarray (4,)
            Motor commands [RPM] (Omega_min when disarmed).
        events : list of Event
            Announcements (failsafe, landing) for STATUSTEXT.
        """
        events: list[Event] = []
        v = self.vehicle
        dt = 1.0 / self.rate_hz if self._t_prev is None else max(t_s - self._t_prev, 0.0)
        self._t_prev = t_s

        # offboard loss failsafe
        if self.mode == "OFFBOARD" and t_s - self.setpoint_time_s > self.params["COM_OF_LOSS_T"]:
            action = OFFBOARD_LOSS_ACTIONS.get(int(self.params["COM_OBL_RC_ACT"]), "HOLD")
            self.counters["failsafes"] += 1
            self._enter(action, t_s, state)
            events.append(Event(SEV_WARNING, f"Failsafe: offboard signal lost, switching to {action}"))

        if not self.armed or self.landed:
            idle = np.full(4, v.rpm_min)
            self.last_output = {"rpm": idle, "path": "idle"}
            if not self.landed and float(state.payload_position[2]) >= self.ground_z_m:
                self.landed = True
                events.append(Event(SEV_CRITICAL, "Ground contact while disarmed"))
            return idle, events

        path = "position"
        if self.mode == "OFFBOARD" and self.setpoint is not None:
            path = self.setpoint.kind
        if path != self._path:
            self.position_controller.reset()
            self.attitude_pid.reset()
            self._path = path

        if path == "position":
            ref = self._position_reference(t_s, state)
            rpm = np.asarray(self.position_controller.update(t_s, state, Reference(**ref)).rpm, dtype=float)
            out = {"rpm": rpm}
        elif path == "attitude":
            rpm = self._attitude_rpm(dt, state, self.setpoint)
            out = {"rpm": rpm}
        else:
            rpm = np.clip(self.setpoint.rpm, v.rpm_min, v.rpm_max)
            out = {"rpm": rpm}
        out["path"] = path
        self.last_output = out

        # takeoff complete -> HOLD
        if self.mode == "TAKEOFF" and float(state.quad_position[2]) <= self._takeoff_target_z + 0.1:
            self._enter("HOLD", t_s, state)
            self._hold.position[2] = self._takeoff_target_z
            events.append(Event(SEV_INFO, "Takeoff complete, holding"))
        # landing detection: the payload has reached the ground plane
        if self.mode == "LAND" and float(state.payload_position[2]) >= self.ground_z_m:
            self.landed = True
            self.armed = False
            events.append(Event(SEV_INFO, "Landing detected"))
            events.append(Event(SEV_INFO, "Disarmed by landing"))
            rpm = np.full(4, v.rpm_min)
        if not np.all(np.isfinite(rpm)):
            rpm = np.asarray(self.position_controller.hover_output().rpm, dtype=float)
        return rpm, events

    def _limit(self, ref: dict, state) -> dict:
        """PX4-like speed limits (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN) on a position reference.

        The position error is clipped so that the PD law of eq. (3.35) settles
        at no more than the limit (K_p e_max = K_d v_max per axis), and the
        velocity feed-forward is clipped to the limit.
        """
        g = self.gains
        r = np.asarray(state.quad_position, dtype=float)
        vxy = self.params["MPC_XY_VEL_MAX"]
        vup, vdn = self.params["MPC_Z_VEL_MAX_UP"], self.params["MPC_Z_VEL_MAX_DN"]
        kp, kd = g.pos_kp_N_per_m, g.pos_kd_N_s_per_m
        e = ref["position"] - r
        exy_max = vxy * min(kd[0] / kp[0] if kp[0] > 0 else math.inf, kd[1] / kp[1] if kp[1] > 0 else math.inf)
        n = math.hypot(e[0], e[1])
        if n > exy_max:
            e[0:2] *= exy_max / n
        ez_scale = kd[2] / kp[2] if kp[2] > 0 else math.inf
        e[2] = min(max(e[2], -vup * ez_scale), vdn * ez_scale)
        v = np.array(ref["velocity"], dtype=float)
        n = math.hypot(v[0], v[1])
        if n > vxy:
            v[0:2] *= vxy / n
        v[2] = min(max(v[2], -vup), vdn)
        out = dict(ref)
        out["position"] = r + e
        out["velocity"] = v
        return out

    def _position_reference(self, t_s: float, state) -> dict:
        return self._limit(self._raw_position_reference(t_s, state), state)

    def _raw_position_reference(self, t_s: float, state) -> dict:
        zero = np.zeros(3)
        hold = self._hold
        if self.mode == "OFFBOARD" and isinstance(self.setpoint, PositionSetpoint):
            sp = self.setpoint
            r = np.asarray(state.quad_position, dtype=float)
            pos = np.where(np.isnan(sp.position), r, sp.position)
            vel = np.where(np.isnan(sp.velocity), 0.0, sp.velocity)
            acc = np.where(np.isnan(sp.acceleration), 0.0, sp.acceleration)
            if math.isfinite(sp.yaw_rad):
                self._yaw_ref = sp.yaw_rad
                yaw_rate = sp.yaw_rate_rad_s if math.isfinite(sp.yaw_rate_rad_s) else 0.0
            elif math.isfinite(sp.yaw_rate_rad_s):
                self._yaw_ref = math.remainder(self._yaw_ref + sp.yaw_rate_rad_s / self.rate_hz, 2 * math.pi)
                yaw_rate = sp.yaw_rate_rad_s
            else:
                yaw_rate = 0.0
            return {"position": pos, "velocity": vel, "acceleration": acc, "jerk": zero, "snap": zero,
                    "yaw_rad": self._yaw_ref, "yaw_rate_rad_s": yaw_rate, "maneuvering": False}
        pos = hold.position.copy()
        vel = zero.copy()
        if self.mode == "LAND":
            speed = self.params["MPC_LAND_SPEED"]
            pos[2] = self._land_start_z + speed * (t_s - self.mode_entered_s)
            vel[2] = speed
        elif self.mode == "TAKEOFF":
            speed = self.params["MPC_TKO_SPEED"]
            z = hold.position[2] - speed * (t_s - self.mode_entered_s)
            if z > self._takeoff_target_z:
                pos[2], vel[2] = z, -speed
            else:
                pos[2] = self._takeoff_target_z
        return {"position": pos, "velocity": vel, "acceleration": zero, "jerk": zero, "snap": zero,
                "yaw_rad": hold.yaw_rad, "maneuvering": False}

    def _attitude_rpm(self, dt: float, state, sp: AttitudeSetpoint) -> np.ndarray:
        q = np.asarray(state.quad_quaternion, dtype=float)
        R = quat_to_rows(*(q / np.linalg.norm(q)))
        Rd = R if sp.quaternion is None else quat_to_rows(*sp.quaternion)
        w = np.asarray(state.quad_body_rate, dtype=float).tolist()
        m, _ = self.attitude_pid.update_rows(dt, R, w, Rd, sp.body_rate_rad_s.tolist(), (0.0, 0.0, 0.0))
        thrust = output_mapping.normalized_to_thrust_N(sp.thrust, self.vehicle)
        rpm, _, _, _ = self.allocator.allocate(thrust, m[0], m[1], m[2])
        return np.asarray(rpm, dtype=float)
