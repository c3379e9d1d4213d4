"""The emulated PX4 multicopter autopilot: modes, commands, failsafes and the choice of cascade. No I/O.

:class:`EmulatedAutopilot` is told the time and the plant state each control
tick and returns the four motor commands; the MAVLink side
(``sim_bridge.vehicle.vehicle``, ``sim_bridge.vehicle.commands``) turns messages into calls of
its methods (the vehicle contract: ``request_mode``, ``arm``, ``takeoff``,
``land``, ``reposition``, ``change_speed``, ``orbit``, ``set_mission``,
``set_mission_current``, ``set_geofence``, ``set_rally``, ``warm_start``, ``update``).

Cascades
--------
``cascade="px4"`` (default): PX4's own multicopter controllers with PX4's
parameters (:mod:`px4_cascade`); autonomous modes move a jerk-limited virtual
setpoint (:mod:`smoothing`; the setpoints of each mode: :mod:`navigation`). ``cascade="thesis"``: the thesis's Controller A
and attitude PID (:mod:`thesis`), what ``hitl`` flies.

Modes (PX4 user guide; px4_custom_mode.h)
-----------------------------------------
HOLD (AUTO.LOITER), POSCTL (MANUAL_CONTROL sticks, :mod:`manual`; holds without them), TAKEOFF,
LAND, OFFBOARD, MISSION, RTL. OFFBOARD is entered only while the setpoint
stream is valid (the newest setpoint younger than min(0.5 s, COM_OF_LOSS_T):
PX4 makes offboard available with the first setpoint); when it goes stale for COM_OF_LOSS_T the vehicle
switches to the COM_OBL_RC_ACT action. Offboard position setpoints follow
PX4's ``trajectory_setpoint`` semantics: position, velocity and acceleration
components that the type_mask ignores are not controlled (NaN), the others
combine as feed-forward; a yaw or a yaw rate.

Ground, takeoff, landing, failures (as PX4; the logic: :mod:`supervision`)
---------------------------------------------------------------------------
* On the ground and armed the motors idle until a mode asks to climb
  (TAKEOFF, MISSION, an offboard setpoint above the vehicle): then the
  vertical speed limit ramps up over MPC_TKO_RAMP_T-like 3 s.
* The land detector (:mod:`land_detector`) declares the landing; after
  COM_DISARM_LAND seconds landed the vehicle disarms.
* Disarmed, the motors stop and the vehicle falls if it is in the air.
* The attitude failure detector (|roll| > FD_FAIL_R or |pitch| > FD_FAIL_P
  for FD_FAIL_*_TTRI) terminates the flight: motors off, disarmed.
* A touchdown of the landing gear faster than SLG_CRASH_SPD is a crash:
  STATUSTEXT, disarm, arming refused afterwards (the vehicle stays down).
* Geofence: beyond GF_MAX_HOR_DIST from home or GF_MAX_VER_DIST above it
  (0 = off), GF_ACTION (1 warning, 2 HOLD, 3 RTL, 4 terminate, 5 LAND).
* Ground station: its HEARTBEATs (:meth:`gcs_heartbeat`) keep the link; lost COM_DL_LOSS_T after
  PX4's 2.5 s heartbeat timeout, NAV_DLL_ACT acts (and gates arming): :mod:`datalink`.
"""
from __future__ import annotations

import math
from collections import deque
from enum import StrEnum
from typing import Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.control.gains import ControllerGains
from companion.frames import quat_to_euler
from companion.geo import GeoReference
from companion.mavlink import output_mapping
from companion.mavlink.px4_modes import Px4Mode
from companion.params import VehicleParams
from sim_bridge.vehicle.autopilot.tasks import NavigatorTask
from sim_bridge.vehicle.autopilot.datalink import GcsLink, ManualControlLink, PendingFailsafe
from sim_bridge.vehicle.autopilot.manual import JOYSTICK_MODES, ManualPosition, StickInput
from sim_bridge.vehicle.autopilot.failsafes import FailureMonitor
from sim_bridge.vehicle.autopilot.land_detector import LandDetector
from sim_bridge.vehicle.autopilot.modes import MissionRunner, Orbit, RtlRunner
from sim_bridge.vehicle.autopilot.braking import BrakingProfile
from sim_bridge.vehicle.autopilot.navigation import TAKEOFF_RAMP_S, Navigation, braking_stop_position
from sim_bridge.vehicle.autopilot.px4_cascade import Px4Cascade
from sim_bridge.vehicle.autopilot.setpoints import (
    SEV_CRITICAL, SEV_INFO, SEV_WARNING, STREAM_PERIOD_S, Event, PositionSetpoint, position_setpoint_valid,
)
from sim_bridge.vehicle.autopilot.smoothing import PositionSmoother
from sim_bridge.vehicle.autopilot.supervision import Supervision
from sim_bridge.vehicle.autopilot.thesis import ThesisCascade
from sim_bridge.vehicle.params import OFFBOARD_LOSS_ACTIONS, ParamStore

ACCEPTED, DENIED = mavlink2.MAV_RESULT_ACCEPTED, mavlink2.MAV_RESULT_DENIED
TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED


class Cascade(StrEnum):
    """Which controller flies the emulated PX4's setpoints; a member equals its string.

    ``px4``: PX4's own cascade (mc_pos_control, mc_att_control, mc_rate_control, allocation), ``serve``'s
    default; ``thesis``: the thesis's Controller A (``hitl``'s vehicle side)."""

    PX4 = "px4"
    THESIS = "thesis"


CASCADES = tuple(c.value for c in Cascade)
POSITION_MODES = (Px4Mode.HOLD, Px4Mode.POSCTL, Px4Mode.TAKEOFF, Px4Mode.LAND, Px4Mode.MISSION, Px4Mode.RTL)
#: manual modes PX4 accepts without sticks; flown as POSCTL (sticks as POSCTL's, none: the vehicle holds)
MANUAL_MODES = (Px4Mode.ALTCTL, Px4Mode.STABILIZED, Px4Mode.MANUAL)
SUPPORTED_MODES = POSITION_MODES + (Px4Mode.OFFBOARD,) + MANUAL_MODES
#: the navigator task each auto mode starts (HOLD, POSCTL and OFFBOARD's fallback: hold)
MODE_TASK = {"TAKEOFF": NavigatorTask.TAKEOFF, "LAND": NavigatorTask.LAND, "MISSION": NavigatorTask.MISSION,
             "RTL": NavigatorTask.RTL}
#: the tasks the thesis cascade flies outside OFFBOARD (as before the PX4 cascade)
THESIS_TASKS = (NavigatorTask.HOLD, NavigatorTask.TAKEOFF, NavigatorTask.LAND)
_DEFAULT_HOME = GeoReference(47.397742, 8.545594, 488.0)


class EmulatedAutopilot(Navigation, Supervision):
    """PX4-like mode logic, failsafes and one of two control cascades.

    The mode setpoints are :class:`~sim_bridge.vehicle.autopilot.navigation.Navigation`'s, the
    ground/landing/failsafe logic :class:`~sim_bridge.vehicle.autopilot.supervision.Supervision`'s;
    this class holds the state, the vehicle contract (commands) and the control tick.

    Parameters
    ----------
    vehicle : VehicleParams
    params : ParamStore
    gains : ControllerGains, optional
        Table 3.2 if None (thesis cascade).
    rate_hz : float
        Control rate [Hz].
    cascade : {"px4", "thesis"}
    home : GeoReference, optional
        Home (local NED origin) for missions; PX4 SITL's Zurich default if None.
    ground_z_m, gear_height_m, gear_half_width_m : float or None
        The ground plane (NED z, None: no ground) and the landing-gear feet
        (body FRD ``(+-w, +-w, h)``), for crash detection.

    Attributes
    ----------
    mode : str;  armed, landed, crashed, terminated : bool
    counters : dict  (setpoints_accepted, setpoints_rejected, failsafes, ...)
    """

    def __init__(self, vehicle: VehicleParams, params: ParamStore, gains: ControllerGains | None = None,
                 rate_hz: float = 100.0, cascade: str = "px4", home: GeoReference | None = None,
                 ground_z_m: float | None = None, gear_height_m: float = 0.3, gear_half_width_m: float = 0.2):
        if cascade not in CASCADES:
            raise ValueError(f"autopilot: expected one of {CASCADES}, got {cascade!r}")
        self.vehicle = vehicle
        self.params = params
        self.cascade = Cascade(cascade)
        self.rate_hz = float(rate_hz)
        self.home = home if home is not None else _DEFAULT_HOME
        self.ground_z_m = ground_z_m
        self.failures = FailureMonitor(ground_z_m, gear_height_m, gear_half_width_m)
        self.gains = gains if gains is not None else ControllerGains()
        params.derive_default("MPC_THR_HOVER", round(output_mapping.hover_thrust_normalized(vehicle), 3))
        self.thesis = ThesisCascade(vehicle, params, self.gains, rate_hz)
        self.px4 = Px4Cascade(vehicle, params)
        self.position_controller = self.thesis.position_controller    # (kept for callers of the thesis path)
        self.land_detector = LandDetector()
        self.smoother = PositionSmoother()
        self.mission = MissionRunner()
        self.rtl = RtlRunner()
        self.geofence_items: list = []
        self.rally_items: list = []
        self.mode = Px4Mode.HOLD
        self.armed = True
        self.landed = False
        self.crashed = False
        self.terminated = False
        self.mode_entered_s = 0.0
        self.setpoint = None
        self.setpoint_time_s = -math.inf
        self._sp_times: deque[float] = deque(maxlen=64)
        self._hold = np.zeros(3)
        self._hold_yaw = 0.0
        self._yaw_ref = 0.0
        self._yaw_sp = 0.0
        self._target = np.zeros(3)
        self._task = NavigatorTask.HOLD
        self._braking: BrakingProfile | None = None     # HOLD entered while moving: onto the loiter point
        self._orbit: Orbit | None = None
        self._offboard_failsafe: str | None = None   # the failsafe mode left OFFBOARD for (stream lost)
        self._user_mode = Px4Mode.HOLD                    # the last non-automatic mode chosen (PX4's intention)
        self.gcs = GcsLink()                          # the ground station's presence (NAV_DLL_ACT)
        self._link_failsafe: PendingFailsafe | None = None
        self._pending_events: list = []                  # texts due at the next tick (link changes, refusals)
        self.manual_link = ManualControlLink()        # MANUAL_CONTROL's presence (NAV_RCL_ACT)
        self.sticks: StickInput | None = None         # the newest MANUAL_CONTROL
        self.manual = ManualPosition()                # POSCTL's stick setpoints
        self._manual_entered_s = math.nan             # mode_entered_s of the mode the sticks last flew
        self.battery_remaining = -1.0                 # the pack's state of charge, set by the vehicle (-1: unknown)
        self._battery_warning = 0                     # PX4's battery warning level (battery_checks)
        self._battery_warning_at_arming = 0
        self._armed_s = -math.inf
        self._speed_override: float | None = None
        self._takeoff_target_z = 0.0
        self._liftoff_s = -math.inf
        self._land_start_z = 0.0
        self._landed_since: float | None = None
        self._path = "position"
        self._landing = False              # this tick flies a landing descent (AUTO.LAND, mission/RTL land)
        self._flew = False                 # took off since arming (which auto-disarm delay applies)
        self._t_prev: float | None = None
        self.last_output: dict = {}
        self.counters = {"setpoints_accepted": 0, "setpoints_rejected": 0, "failsafes": 0}
        self.takeoff_from_ground = False   # never set: the plant has ground contact (kept for old callers)

    # ------------------------------------------------------------------ state
    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        if self.landed:
            return mavlink2.MAV_LANDED_STATE_ON_GROUND
        if self._task == NavigatorTask.LAND or self._landing:   # AUTO.LAND, and the landings of missions and RTL
            return mavlink2.MAV_LANDED_STATE_LANDING
        if self._task == NavigatorTask.TAKEOFF or (
                self._task == NavigatorTask.MISSION and self.mission.taking_off):
            return mavlink2.MAV_LANDED_STATE_TAKEOFF
        return mavlink2.MAV_LANDED_STATE_IN_AIR

    @staticmethod
    def yaw_rad(state) -> float:
        """The vehicle's heading [rad] (body-frame setpoints are rotated by it)."""
        return float(quat_to_euler(state.quad_quaternion)[2])

    @property
    def task(self) -> NavigatorTask:
        """The navigator task flying now: hold, takeoff, land, mission, rtl or orbit (POSCTL's orbit sub mode)."""
        return self._task

    @property
    def mission_current_seq(self) -> int:
        return self.mission.current

    def reset(self, t_s: float, state, armed: bool = True, landed: bool = False) -> None:
        """Start (or restart) in HOLD at the plant's current position (airborne, or landed on the ground)."""
        self.armed = armed
        self.landed = landed
        self._flew = not landed
        self.crashed = self.terminated = False
        self.setpoint = None
        self.setpoint_time_s = -math.inf
        self._sp_times.clear()
        self.thesis.reset()
        self.px4.reset()
        self.land_detector.reset(landed)
        self._landed_since = None
        self.failures.reset(landed)
        self._enter("HOLD", t_s, state)
        self._t_prev = None

    def warm_start(self, t_s: float, state) -> None:
        """Restart armed in HOLD at the plant's current position, keeping the controllers' integrators.

        For a boot after a settling hover: the integrals (the trim a hover has
        learnt) survive, everything else is reset as in :meth:`reset`, and the
        next :meth:`update` uses the nominal tick ``1 / rate_hz``.
        """
        saved = self.thesis.integrators()
        vel_int = self.px4.position_control.vel_int.copy()
        rate_int = self.px4.rate_control.rate_int.copy()
        self.reset(t_s, state, armed=True)
        self.thesis.set_integrators(saved)
        self.px4.position_control.vel_int, self.px4.rate_control.rate_int = vel_int, rate_int

    def _enter(self, mode: str, t_s: float, state, task: NavigatorTask | None = None) -> None:
        r = np.asarray(state.quad_position, dtype=float)
        yaw = float(quat_to_euler(state.quad_quaternion)[2])
        self._hold = r.copy()
        self._hold_yaw = self._yaw_ref = self._yaw_sp = yaw
        self._target = r.copy()
        self._braking = None
        if mode == "HOLD" and task is None and not self.landed:
            # PX4's Loiter: the point the braking distance ahead, reached on a jerk-limited brake
            self._target = braking_stop_position(r, state.quad_velocity, self.params)
            if float(np.linalg.norm(self._target - r)) > 1e-3:
                p = self.params
                self._braking = BrakingProfile(r, state.quad_velocity, self._target,
                                               min(p["MPC_ACC_HOR"], p["MPC_ACC_HOR_MAX"]), p["MPC_JERK_AUTO"],
                                               acc_z_m_s2=p["MPC_ACC_DOWN_MAX"])
        if mode == "LAND":
            self._land_start_z = float(r[2])
        self.mode = Px4Mode(mode)
        self._task = task or MODE_TASK.get(mode, NavigatorTask.HOLD)
        self.mode_entered_s = t_s
        self._offboard_failsafe = None      # any mode change ends a pending return to OFFBOARD
        self.smoother.reset(r, state.quad_velocity)
        if self._task == NavigatorTask.RTL:
            self.rtl.start(r, self.params)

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
        """True while the newest setpoint is younger than min(0.5 s, COM_OF_LOSS_T).

        PX4's commander (``offboard_control_update``) makes offboard available with
        the first setpoint (its hysteresis acts only on the loss), which is why
        MAVSDK's examples may set one setpoint and start offboard at once; a
        setpoint older than the 2 Hz period (0.5 s) is not a stream.
        """
        if self.setpoint is None:
            return False
        age = t_s - self.setpoint_time_s
        return -1e-9 <= age <= min(STREAM_PERIOD_S, self.params["COM_OF_LOSS_T"])

    # --------------------------------------------------------------- commands
    def request_mode(self, mode: str, t_s: float, state) -> tuple[int, str]:
        """Switch mode if allowed; returns (MAV_RESULT, explanation)."""
        if mode not in SUPPORTED_MODES:
            return DENIED, f"mode {mode} not supported by this vehicle"
        self._offboard_failsafe = None       # the user chose a mode: no return to OFFBOARD
        self._link_failsafe = None            # ... and takes over from a datalink-loss failsafe
        if mode == self.mode and mode not in ("MISSION", "TAKEOFF"):
            return ACCEPTED, ""
        # OFFBOARD without a setpoint stream is ACCEPTED as by PX4: the offboard-loss failsafe then
        # acts (armed) and the vehicle returns to OFFBOARD when the stream comes
        if mode == "TAKEOFF":
            return self.takeoff(math.nan, t_s, state)
        if mode == "MISSION":
            # PX4 accepts the mode without a (valid) mission; MISSION_START is what it refuses
            self.mission.start(self.landed, np.asarray(state.quad_position), self.home, self.params)
        self._enter(mode, t_s, state)
        if mode in ("HOLD", "POSCTL", "OFFBOARD") + MANUAL_MODES:
            self._user_mode = Px4Mode(mode)
        if self.landed and mode in ("HOLD", "POSCTL", "LAND", "RTL"):
            self._task = NavigatorTask.HOLD if mode != "LAND" else NavigatorTask.LAND
        return ACCEPTED, ""

    def arm(self, arm: bool, force: bool, t_s: float, state) -> tuple[int, str]:
        """MAV_CMD_COMPONENT_ARM_DISARM. Arming an armed vehicle is accepted; disarming in air needs force."""
        if arm:
            if self.crashed and not force:
                return DENIED, "Arming denied: the vehicle crashed (restart the simulation)"
            if not self.armed and self.mode == "OFFBOARD" and not self.offboard_stream_ok(t_s):
                return TEMPORARILY_REJECTED, "Arming denied: offboard mode without a setpoint stream"
            if not self.armed and int(self.params["NAV_DLL_ACT"]) > 0 and self.gcs.lost:
                return TEMPORARILY_REJECTED, "Arming denied: Resolve system health failures first"  # PX4's
            if not self.armed:
                self.armed = True
                self._armed_s = t_s
                text = "Armed by external command"
                self._flew = not self.landed
                self.terminated = False
                self._landed_since = t_s if self.landed else None
                self.thesis.reset()
                self.px4.reset()
                return ACCEPTED, text
            return ACCEPTED, ""
        if not self.armed:
            return ACCEPTED, ""
        if not self.landed and not force:
            return DENIED, "Disarming denied: not landed"
        self.armed = False
        return ACCEPTED, "Disarmed by external command"

    def takeoff(self, altitude_above_home_m: float, t_s: float, state) -> tuple[int, str]:
        """MAV_CMD_NAV_TAKEOFF: climb to the altitude (NaN: MIS_TAKEOFF_ALT) at MPC_TKO_SPEED, then HOLD."""
        alt = altitude_above_home_m if math.isfinite(altitude_above_home_m) else self.params["MIS_TAKEOFF_ALT"]
        text = "" if math.isfinite(altitude_above_home_m) else f"Using default takeoff altitude: {alt:.1f} m"
        if not 0.0 < alt < 1000.0:
            return DENIED, f"Takeoff denied: altitude {alt} m"
        self._enter("TAKEOFF", t_s, state)       # disarmed: PX4 accepts and switches to AUTO.TAKEOFF
        self._takeoff_target_z = min(-alt, float(state.quad_position[2]))
        self._target = np.array([self._hold[0], self._hold[1], self._takeoff_target_z])
        return ACCEPTED, text

    def land(self, t_s: float, state) -> tuple[int, str]:
        """MAV_CMD_NAV_LAND: descend (MPC_LAND_SPEED near the ground) until the land detector says landed."""
        if self.landed:
            self.mode = Px4Mode.LAND
            self._task = NavigatorTask.LAND
            return ACCEPTED, ""
        self._enter("LAND", t_s, state)
        return ACCEPTED, "Landing at current position"

    def reposition(self, t_s: float, state, north_m: float, east_m: float, down_m: float,
                   ground_speed_m_s: float = math.nan, yaw_rad: float = math.nan) -> tuple[int, str]:
        """MAV_CMD_DO_REPOSITION: HOLD at a new point (NaN components keep the current value)."""
        if not self.armed or self.landed:
            return ACCEPTED, ""                    # PX4 accepts it on the ground; nothing flies
        vals = [north_m, east_m, down_m, ground_speed_m_s, yaw_rad]
        if any(math.isinf(v) for v in vals):
            return DENIED, "Reposition denied: infinite parameter"
        r = np.asarray(state.quad_position, dtype=float)
        if not any(math.isfinite(v) for v in (north_m, east_m, down_m)):
            # all NaN: PX4's "pause", the braking stop ahead (navigator's calculate_breaking_stop)
            r = braking_stop_position(r, state.quad_velocity, self.params)
        target = np.array([north_m if math.isfinite(north_m) else r[0], east_m if math.isfinite(east_m) else r[1],
                           down_m if math.isfinite(down_m) else r[2]])
        if float(np.linalg.norm(target - r)) > 1.0e4:
            return DENIED, "Reposition denied: too far"
        if self.failures.outside_fence(float(target[0]), float(target[1])):
            # PX4's navigator checks the target first: ACCEPTED, said, and not flown (measured on v1.17)
            self._pending_events.append(Event(SEV_CRITICAL, "Reposition is outside geofence"))
            return ACCEPTED, ""
        self._enter("HOLD", t_s, state)
        self._target = target
        if math.isfinite(yaw_rad):
            self._hold_yaw = yaw_rad
        if math.isfinite(ground_speed_m_s) and ground_speed_m_s > 0:
            self._speed_override = float(ground_speed_m_s)
        return ACCEPTED, ""

    def change_speed(self, ground_speed_m_s: float) -> tuple[int, str]:
        """MAV_CMD_DO_CHANGE_SPEED: cruise speed of the autonomous modes (-1: back to MPC_XY_CRUISE)."""
        if not math.isfinite(ground_speed_m_s) or ground_speed_m_s == 0 or ground_speed_m_s > 20.0:
            return DENIED, f"Speed change denied: {ground_speed_m_s}"
        self._speed_override = None if ground_speed_m_s < 0 else float(ground_speed_m_s)
        return ACCEPTED, ""

    def orbit(self, t_s: float, state, centre_north_m: float, centre_east_m: float, centre_down_m: float,
              radius_m: float, velocity_m_s: float, yaw_behaviour: int = 0) -> tuple[int, str]:
        """MAV_CMD_DO_ORBIT: circle a centre (NaN: around the current position) at a radius and speed."""
        if not self.armed or self.landed:           # PX4 accepts it on the ground and shows the orbit mode
            self._enter("POSCTL", t_s, state)
            return ACCEPTED, ""
        if not (math.isfinite(radius_m) and 1.0 <= abs(radius_m) <= 1000.0):
            return DENIED, f"Orbit denied: radius {radius_m}"
        v = velocity_m_s if math.isfinite(velocity_m_s) else 1.0
        if abs(v) > 10.0:
            return DENIED, f"Orbit denied: velocity {velocity_m_s}"
        r = np.asarray(state.quad_position, dtype=float)
        c = np.array([centre_north_m if math.isfinite(centre_north_m) else r[0],
                      centre_east_m if math.isfinite(centre_east_m) else r[1],
                      centre_down_m if math.isfinite(centre_down_m) else r[2]])
        self._enter("POSCTL", t_s, state, task=NavigatorTask.ORBIT)
        angle = math.atan2(r[1] - c[1], r[0] - c[0]) if math.hypot(r[0] - c[0], r[1] - c[1]) > 0.1 else 0.0
        self._orbit = Orbit(c, float(radius_m), float(v), int(yaw_behaviour), angle)
        return ACCEPTED, ""

    def set_mission(self, items: Sequence) -> None:
        """Replace the mission plan (current item 0)."""
        self.mission.set_items(items)

    def set_mission_current(self, seq: int) -> bool:
        return self.mission.set_current(int(seq))

    def set_geofence(self, items: Sequence) -> None:
        """Store the geofence plan; its polygons and circles act with GF_ACTION as GF_MAX_HOR/VER_DIST do."""
        self.geofence_items = list(items)
        self.failures.set_fence(self.geofence_items, self.home)

    def set_rally(self, items: Sequence) -> None:
        """Store the rally points (Return flies home: rally points are not used)."""
        self.rally_items = list(items)

    def manual_control(self, x: int, y: int, z: int, r: int, t_s: float) -> bool:
        """MANUAL_CONTROL (a joystick) at vehicle time ``t_s``; False when COM_RC_IN_MODE does not take it."""
        if int(self.params["COM_RC_IN_MODE"]) not in JOYSTICK_MODES:
            return False
        self.sticks = StickInput.from_manual_control(x, y, z, r, t_s)
        text = self.manual_link.received(t_s)
        if text:
            self._pending_events.append(Event(SEV_INFO, text))
        return True

    def _sticks_fly(self, t_s: float) -> bool:
        """POSCTL (and the manual modes flown as POSCTL) with manual control present: the sticks fly."""
        return (self.mode in ("POSCTL",) + MANUAL_MODES and self.sticks is not None
                and self.manual_link.present(t_s, self.params["COM_RC_LOSS_T"]))

    def gcs_heartbeat(self, t_s: float) -> None:
        """A HEARTBEAT from a ground station (MAV_TYPE_GCS) at vehicle time ``t_s``."""
        text = self.gcs.heartbeat(t_s)
        if text:
            self._pending_events.append(Event(SEV_INFO, text))

    # ------------------------------------------------------------------- loop
    def update(self, t_s: float, state) -> tuple[np.ndarray, list]:
        """One control tick: mode logic, failsafes, land detection and motor commands.

        Returns
        -------
        rpm : ndarray (4,)
            Motor commands [RPM] (``rpm_min`` when disarmed; the vehicle also stops the motors).
        events : list of Event and MissionEvent
        """
        events: list = self._pending_events
        self._pending_events = []
        dt = 1.0 / self.rate_hz if self._t_prev is None else max(t_s - self._t_prev, 0.0)
        self._t_prev = t_s
        self._offboard_supervision(t_s, state, events)
        self._check_link_and_battery_failsafes(t_s, state, events)
        self._check_ground_impact(state, events)
        if self.armed and not self.landed:
            self._check_attitude_failure(t_s, state, events)
            self._check_geofence(t_s, state, events)
        self.px4.estimate(dt, state)
        idle = np.full(4, self.vehicle.rpm_min)
        if not self.armed:
            self.landed = self._touching(state) or self.landed
            self.last_output = {"rpm": idle, "path": "off"}
            self._drain_mission_events(events)
            return idle, events
        spooling = self.cascade == "px4" and t_s - self._armed_s < self.params["COM_SPOOLUP_TIME"]
        if self.landed and (spooling or not self._wants_climb(state)):     # PX4 spools up before a takeoff
            rpm = self.px4.idle()
            self.thesis.reset()
            self.last_output = {"rpm": rpm, "path": "idle"}
            self._auto_disarm(t_s, events)
            self._drain_mission_events(events)
            return rpm, events
        if self.landed:                     # lift off
            self.landed = False
            self._flew = True
            self._landed_since = None
            self._liftoff_s = t_s
            events.append(Event(SEV_INFO, "Takeoff detected"))
            self.land_detector.reset(False)
            self.smoother.reset(state.quad_position, (0.0, 0.0, 0.0))
        rpm = self._control(t_s, dt, state, events)
        self._detect_landing(t_s, state, events)
        self._drain_mission_events(events)
        return rpm, events

    # ------------------------------------------------------------ internals
    def _takeoff_ramp(self, t_s: float, state, pos, vel, acc):
        """PX4's takeoff ramp (mc_pos_control ``TakeoffHandling``): over MPC_TKO_RAMP_T after lift-off is
        asked, the vertical velocity setpoint goes from g / MPC_Z_VEL_P_ACC downwards (the thrust starts at
        zero) to the climb the mode asks for (MPC_TKO_SPEED when none); the vertical position is not
        controlled meanwhile, and the auto trajectory restarts from the state the ramp ends in."""
        progress = (t_s - self._liftoff_s) / max(self.params["MPC_TKO_RAMP_T"], 1e-6)
        vz_init = self.vehicle.gravity_m_s2 / self.params["MPC_Z_VEL_P_ACC"]
        z = float(state.quad_position[2])
        if self.mode == "OFFBOARD":
            want = float(vel[2]) if math.isfinite(vel[2]) else 0.0
            if math.isfinite(pos[2]) and pos[2] < z - 0.05:
                want = min(want, -self.params["MPC_TKO_SPEED"])
        else:
            want = -self.params["MPC_TKO_SPEED"] if self._target[2] < z - 0.05 else 0.0
        pos, vel, acc = np.array(pos, dtype=float), np.array(vel, dtype=float), np.array(acc, dtype=float)
        pos[2], acc[2] = np.nan, np.nan
        vel[2] = vz_init + (want - vz_init) * progress
        if self.mode != "OFFBOARD":
            self.smoother.reset(state.quad_position, state.quad_velocity)
        return pos, vel, acc, None

    def _offboard_supervision(self, t_s: float, state, events: list) -> None:
        """PX4's offboard-loss failsafe (COM_OF_LOSS_T, COM_OBL_RC_ACT 0-7) and its clearing.

        Armed in OFFBOARD with the newest setpoint (or the mode switch, if later) older than
        COM_OF_LOSS_T: the COM_OBL_RC_ACT action. The user's choice stays OFFBOARD, so when the stream
        is back the vehicle returns to OFFBOARD, as PX4's failsafe state machine does.
        """
        if self._offboard_failsafe is not None:
            if self.mode == self._offboard_failsafe and self.armed and self.offboard_stream_ok(t_s):
                self.mode, self._task, self.mode_entered_s = Px4Mode.OFFBOARD, NavigatorTask.HOLD, t_s
                self._offboard_failsafe = None
                events.append(Event(SEV_INFO, "Failsafe mode deactivated"))
            return
        if self.mode != "OFFBOARD" or not self.armed:
            return
        if t_s - max(self.setpoint_time_s, self.mode_entered_s) <= self.params["COM_OF_LOSS_T"]:
            return
        action = OFFBOARD_LOSS_ACTIONS.get(int(self.params["COM_OBL_RC_ACT"]), "POSCTL")
        self.counters["failsafes"] += 1
        events.append(Event(SEV_WARNING, "Failsafe activated"))
        if action == "TERMINATE":
            self._terminate(events, "Flight terminated: offboard signal lost")
            return
        if action == "DISARM":
            self.armed = False
            return
        self._enter(action, t_s, state)
        self._offboard_failsafe = action

    def _offboard_or_hold(self, dt: float, state):
        """OFFBOARD's setpoint, or PX4's "stop and wait" (zero velocity) without a valid one."""
        sp = self.setpoint
        if isinstance(sp, PositionSetpoint) and position_setpoint_valid(sp):
            return self._offboard_setpoint(dt, state)
        nan3 = np.full(3, np.nan)
        return nan3, np.zeros(3), nan3, self._hold_yaw, 0.0

    def _drain_mission_events(self, events: list) -> None:
        if self.mission.events:
            events.extend(self.mission.events)
            self.mission.events.clear()

    def _control(self, t_s: float, dt: float, state, events: list) -> np.ndarray:
        self._landing = False
        path = "position"
        if self.mode == "OFFBOARD" and self.setpoint is not None and self.offboard_stream_ok(t_s):
            path = self.setpoint.kind
        if path != self._path:
            self.thesis.reset()
            self.px4.position_control.reset()
            self._path = path
        tilt = None
        up = None
        if t_s - self._liftoff_s < TAKEOFF_RAMP_S:
            up = max(self.params["MPC_Z_VEL_MAX_UP"] * (t_s - self._liftoff_s) / TAKEOFF_RAMP_S, 0.2)
        if path == "actuator":
            rpm = np.clip(self.setpoint.rpm, self.vehicle.rpm_min, self.vehicle.rpm_max)
            self.px4.thrust = output_mapping.thrust_N_to_normalized(
                float(np.sum(self.vehicle.k_t_N_per_rpm2 * rpm ** 2)), self.vehicle)
            self.thesis.thrust = self.px4.thrust
        elif path == "attitude":
            sp = self.setpoint
            if self.cascade == "thesis":
                rpm = self.thesis.attitude(dt, state, sp.quaternion, sp.body_rate_rad_s, sp.thrust)
            elif sp.quaternion is None:
                rpm = self.px4.rates(dt, state, sp.body_rate_rad_s, sp.thrust)
            else:
                rpm = self.px4.attitude(dt, state, sp.quaternion, sp.thrust, float(sp.body_rate_rad_s[2]))
        elif self.cascade == "thesis" and (self.mode == "OFFBOARD" or self._task in THESIS_TASKS):
            rpm, out = self.thesis.position(t_s, state, self._thesis_reference(t_s, state))
            self._thesis_transitions(t_s, state, events)
            self.last_output = dict(out, path=path)
            return rpm
        else:
            if self.mode == "OFFBOARD":
                pos, vel, acc, yaw, ys = self._offboard_or_hold(dt, state)
            elif self._sticks_fly(t_s):
                if self._manual_entered_s != self.mode_entered_s:
                    self._manual_entered_s = self.mode_entered_s
                    self.manual.reset(state.quad_position, state.quad_velocity, self.yaw_rad(state))
                pos, vel, acc, yaw, ys = self.manual.update(dt, self.sticks, state.quad_position, state.quad_velocity,
                                                            self.yaw_rad(state), self.params)
                self.smoother.reset(state.quad_position, state.quad_velocity)
                self._target = np.array(state.quad_position, dtype=float)
            else:
                pos, vel, acc, yaw, ys = self._auto_setpoint(t_s, dt, state, events)
            if self.cascade == "px4" and t_s - self._liftoff_s < self.params["MPC_TKO_RAMP_T"]:
                pos, vel, acc, up = self._takeoff_ramp(t_s, state, pos, vel, acc)
            if self.cascade == "thesis":
                zero = np.zeros(3)
                r = np.asarray(state.quad_position, dtype=float)
                ref = {"position": np.where(np.isnan(pos), r, pos), "velocity": np.nan_to_num(vel),
                       "acceleration": np.nan_to_num(acc), "jerk": zero, "snap": zero,
                       "yaw_rad": yaw if math.isfinite(yaw) else self._hold_yaw, "yaw_rate_rad_s": ys,
                       "maneuvering": False}
                rpm, _ = self.thesis.position(t_s, state, ref)
            else:
                rpm = self.px4.position(dt, state, pos, vel, acc, yaw, ys, tilt_max_deg=tilt, speed_up_max=up)
        self.last_output = {"rpm": rpm, "path": path}
        return rpm
