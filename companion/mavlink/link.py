"""The companion's view of one vehicle over MAVLink: heartbeat tracking, telemetry state, commands.

:class:`VehicleLink` wraps a :class:`companion.mavlink.transport.MavlinkLink`
and runs two asyncio tasks: one reading every accepted message into a
:class:`Telemetry` snapshot (and resolving pending COMMAND_ACKs), one sending
the companion's own HEARTBEAT at 1 Hz (MAV_TYPE_ONBOARD_CONTROLLER, as MAVSDK
and PX4 expect from an offboard computer). Commands are COMMAND_LONG with
retries, awaited without ever blocking the loop (MAVSDK style).

Telemetry used (PX4 message names; rates are requested with
MAV_CMD_SET_MESSAGE_INTERVAL by :meth:`VehicleLink.request_telemetry`):

* HEARTBEAT: flight mode (PX4 custom mode), armed flag.
* EXTENDED_SYS_STATE: ``landed_state`` (MAV_LANDED_STATE_*; PX4 streams it by default),
  used to see a LAND finish (``slungload fly --land``).
* ODOMETRY (preferred: one message, one time stamp for the whole state):
  position (MAV_FRAME_LOCAL_NED), quaternion, body rates, velocity in the
  child frame (MAV_FRAME_BODY_FRD, as PX4 sends it, rotated to NED here; or
  MAV_FRAME_LOCAL_NED). Once ODOMETRY is seen, the two messages below no
  longer update the state (no mixing of time stamps).
* LOCAL_POSITION_NED: ``r^q`` [m], ``v^q`` [m/s] (NED, as slungload).
* ATTITUDE_QUATERNION: ``q^Q`` (w, x, y, z, body to NED) and ``omega^Q`` [rad/s] (FRD body).
* HIGHRES_IMU: specific force in FRD [m/s^2], for ``a^q = R_IQ f + g`` (Algorithm 4
  plans from the measured acceleration); without it ``a^q`` is 0.
* LANDING_TARGET: the downward camera, ``angle_x = atan(tan theta_x)``,
  ``angle_y = atan(tan theta_y)`` [rad], MAV_FRAME_BODY_FRD (docs/architecture.md).
* DEBUG_VECT "PAYLOAD_P"/"PAYLOAD_V": true payload state that sim_bridge sends for
  evaluation only (never fed to a controller).

Times: ``Telemetry.t_s`` is the vehicle's ``time_boot_ms`` / ``time_usec`` of
the latest state message [s] (the vehicle's clock; under ``--speed`` this is
simulated time). ``last_rx_monotonic`` is this process's ``time.monotonic()``
at reception (used for link-loss detection, in wall-clock time).

Every state message's stamp is checked against the vehicle's clock before its state is used
(:class:`companion.estimation.vehicle_time.VehicleTimeline`): a stamp more than 0.25 s
ahead of the newest time (plus the wall time since it arrived) or more than 1 s behind it is
rejected and counted (the state is not used, the clock does not move); three stamps in a row on
a new clock far behind are a clock reset (vehicle reboot, simulator restart), taken and counted
(``telemetry_clock_resets``; the estimators restart when the tick time goes back). Counters:
:meth:`VehicleLink.clock_stats` (metrics.json ``link_telemetry_*``).
"""
from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.control.interface import Measurement
from companion.estimation.vehicle_time import REJECTED, VehicleTimeline
from companion.frames import GRAVITY_M_S2, quat_to_rotation
from companion.mavlink import px4_modes
from companion.mavlink.tasks import ErrorCounts, cancel_and_reap
from companion.mavlink.transport_frames import SequenceTracker
from companion.errors import SlungloadError

#: Default telemetry rates [Hz] requested from the vehicle.
DEFAULT_RATES_HZ: dict[int, float] = {
    mavlink2.MAVLINK_MSG_ID_ODOMETRY: 100.0,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 100.0,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 100.0,
    mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU: 100.0,
    mavlink2.MAVLINK_MSG_ID_LANDING_TARGET: 50.0,
    # heights are measured from home: a home PX4 moves (it re-sets it at arming) is seen within 0.5 s
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
    # the simulator's true payload state, evaluation only (PX4 sends DEBUG_VECT only when
    # something publishes it, so asking costs nothing on a real vehicle)
    mavlink2.MAVLINK_MSG_ID_DEBUG_VECT: 100.0,
}

#: Not asked for: HEARTBEAT (PX4 sends it at 1 Hz and on every mode change; it answers ACCEPTED to
#: SET_MESSAGE_INTERVAL but keeps 1 Hz, MESSAGE_INTERVAL 1000000 us, measured on v1.17), SYS_STATUS,
#: GPS_RAW_INT and EXTENDED_SYS_STATE (PX4's onboard link streams them by default at about 5, 10 and
#: 5 Hz; v1.17 answers MAV_RESULT_FAILED to an interval for EXTENDED_SYS_STATE).

#: Messages that carry the state the control task needs on every tick.
STATE_MESSAGES = (mavlink2.MAVLINK_MSG_ID_ODOMETRY, mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                  mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mavlink2.MAVLINK_MSG_ID_DEBUG_VECT)


def telemetry_rates(control_rate_hz: float, base: dict[int, float] | None = None) -> dict[int, float]:
    """Requested rates [Hz]: ``base`` (default :data:`DEFAULT_RATES_HZ`) with the state messages at
    no less than the control rate, so that every control tick has a fresh state."""
    rates = dict(DEFAULT_RATES_HZ if base is None else base)
    for mid in STATE_MESSAGES:
        if mid in rates:
            rates[mid] = max(rates[mid], float(control_rate_hz))
    return rates


COMPANION_COMPONENT_ID = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
COMPANION_SYSTEM_ID = 245
#: A heartbeat behind the last one taken is stale only within this time of it [s] (a reordering link
#: delays by its jitter; a longer gap is an outage, after which seq says nothing about age).
STALE_HEARTBEAT_WINDOW_S = 0.5


class CommandError(SlungloadError, RuntimeError):
    """A COMMAND_LONG was refused (``result``: the MAV_RESULT) or never acknowledged (``result`` None)."""

    def __init__(self, text: str, result: int | None = None, command: int | None = None):
        super().__init__(text)
        self.result, self.command = result, command


@dataclass
class CameraSample:
    """One LANDING_TARGET sample: the camera's tan values at vehicle time ``t_s``."""

    t_s: float
    tan_x: float
    tan_y: float


@dataclass
class Telemetry:
    """Latest vehicle state seen on the link (NED, SI; see the module docstring)."""

    t_s: float = math.nan
    position: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    velocity: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quaternion: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    body_rate: np.ndarray = field(default_factory=lambda: np.zeros(3))
    position_t_s: float = math.nan
    attitude_t_s: float = math.nan
    mode: str = "UNKNOWN"
    armed: bool = False
    system_status: int = 0
    landed_state: int = 0           # MAV_LANDED_STATE_UNDEFINED until EXTENDED_SYS_STATE arrives
    camera: CameraSample | None = None
    camera_samples: int = 0
    true_payload_position: np.ndarray | None = None
    true_payload_velocity: np.ndarray | None = None
    true_payload_t_s: float = math.nan
    #: HOME_POSITION in the vehicle's local NED frame [m] (PX4's EKF origin frame), NaN until received
    home_position_local: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    home_updates: int = 0
    #: SYS_STATUS: the MAV_SYS_STATUS_PREARM_CHECK bit of onboard_control_sensors_health (None: not seen)
    prearm_ok: bool | None = None
    #: the vehicle ever reported the pre-arm bit (present, enabled or healthy): it uses it
    prearm_reported: bool = False
    #: GPS_RAW_INT.fix_type (GPS_FIX_TYPE_*; None until received)
    gps_fix_type: int | None = None
    #: AUTOPILOT_VERSION (None until received): flight_sw_version and capabilities bit fields
    flight_sw_version: int | None = None
    capabilities: int | None = None

    @property
    def has_home(self) -> bool:
        return bool(np.all(np.isfinite(self.home_position_local)))

    def measurement(self, payload_position=None, payload_velocity=None) -> Measurement:
        """The controller's input from this snapshot: the quadrotor's state as received and the payload
        given (the camera's estimate or its swing-free fallback [m, m/s]; None: not measured).
        The arrays are this snapshot's own (each message replaces them, none is written in place)."""
        return Measurement(self.position, self.velocity, self.quaternion, self.body_rate,
                           payload_position, payload_velocity)

    @property
    def valid(self) -> bool:
        """True once position, velocity and attitude have all been received."""
        return bool(np.all(np.isfinite(self.position)) and np.all(np.isfinite(self.velocity))
                    and math.isfinite(self.attitude_t_s))


#: State fields that must be finite for a telemetry message to be used (covariances may be NaN: unknown).
_FINITE_FIELDS = {
    "ODOMETRY": ("x", "y", "z", "q", "vx", "vy", "vz", "rollspeed", "pitchspeed", "yawspeed"),
    "LOCAL_POSITION_NED": ("x", "y", "z", "vx", "vy", "vz"),
    "ATTITUDE_QUATERNION": ("q1", "q2", "q3", "q4", "rollspeed", "pitchspeed", "yawspeed"),
    "DEBUG_VECT": ("x", "y", "z"),
}


def _nonfinite_state(msg) -> bool:
    names = _FINITE_FIELDS.get(msg.get_type())
    if not names:
        return False
    for n in names:
        v = getattr(msg, n, 0.0)
        for x in (v if isinstance(v, (list, tuple)) else (v,)):
            if isinstance(x, float) and not math.isfinite(x):
                return True
    return False


class _LinkCounts(ErrorCounts):
    """The telemetry handler's errors by kind plus the vehicle clock's counters (:meth:`VehicleLink.clock_stats`),
    which reach metrics.json with them (``link_telemetry_future_rejected``, ...)."""

    def __init__(self, timeline: VehicleTimeline):
        super().__init__()
        self._timeline = timeline

    def as_metrics(self) -> dict[str, int]:
        return {**super().as_metrics(), **self._timeline.stats("telemetry")}


class VehicleLink:
    """One PX4-style vehicle on a MAVLink link (see the module docstring).

    Parameters
    ----------
    link : MavlinkLink
        An open transport (``companion.mavlink.transport.open_link``).
    target_system, target_component : int, optional
        The vehicle; by default the first autopilot heartbeat decides.
    g : float
        Gravity [m/s^2] for the acceleration from HIGHRES_IMU.
    """

    def __init__(self, link, target_system: int | None = None, target_component: int | None = None,
                 g: float = GRAVITY_M_S2):
        self.link = link
        self.mav = link.mav
        self.target_system = target_system
        self.target_component = target_component
        self.g = float(g)
        self.telemetry = Telemetry()
        self.last_rx_monotonic: float = math.nan        # any message from the vehicle
        self.last_state_monotonic: float = math.nan     # last position/attitude message
        self.last_heartbeat_monotonic: float = math.nan
        self.heartbeats = 0
        self._heartbeat_event = asyncio.Event()
        #: set whenever a state message (ODOMETRY / LOCAL_POSITION_NED / ATTITUDE) arrives
        self.state_event = asyncio.Event()
        self._acks: dict[int, asyncio.Future] = {}
        self._tasks: list[asyncio.Task] = []
        self._rx_times: deque[float] = deque(maxlen=400)
        #: sequence accounting per (system, component) stream: MAVLink's seq counts per sender
        self._seqs: dict[tuple[int, int], SequenceTracker] = {}
        #: HEARTBEATs older than the last one taken from their sender (a reordering link): their mode
        #: and armed state are older than what is known, so they do not replace it
        self.stale_heartbeats = 0
        self._last_heartbeat: dict[tuple[int, int], tuple[int, int, float]] = {}  # stream -> (seq, frames, monotonic)
        self.nonfinite_telemetry = 0
        self.rx_count = 0
        #: frames received from the vehicle per message id (the stream keeper's rates)
        self.msg_counts: dict[int, int] = {}
        #: the rates asked for with SET_MESSAGE_INTERVAL and accepted, message id -> Hz
        self.requested_rates_hz: dict[int, float] = {}
        self.statustexts: list[str] = []
        self._camera_listeners = []
        self.odometry_seen = False
        #: NED z [m] in the vehicle's local frame of the origin slungload measures from (home: every
        #: height is measured from it, ``companion.mavlink.flight``); positions received are shifted by it,
        #: setpoints sent are shifted back (:meth:`to_vehicle_frame`). 0: the vehicle's own local origin.
        self.frame_origin_z_m = 0.0
        #: also send a ground-station HEARTBEAT (MAV_TYPE_GCS, component MAV_COMP_ID_MISSIONPLANNER) each
        #: second: PX4 v1.13 sends STATUSTEXT on a link only after one (``autopilot.sends_statustext_to_gcs_only``)
        self.announce_gcs = False
        self._autopilot_version = asyncio.Event()
        #: the vehicle's clock as its state stamps show it: future / far-back stamps rejected, resets
        #: confirmed (``companion.estimation.vehicle_time``)
        self.timeline = VehicleTimeline()
        #: errors survived by the telemetry handler, by kind (status line, metrics ``link_errors_*``),
        #: with the clock's counters (metrics ``link_telemetry_*``)
        self.errors = _LinkCounts(self.timeline)

    # ------------------------------------------------------------ lifecycle
    def start(self, heartbeat_hz: float = 1.0) -> None:
        """Start the intake and heartbeat tasks on the running loop."""
        if self._tasks:
            return
        try:      # frames of ids the dialect cannot decode too: their sequence numbers count (no false loss)
            self.link.add_listener(self._on_message, unknown=True)
        except TypeError:                    # a transport without that option
            self.link.add_listener(self._on_message)
        self._tasks.append(asyncio.create_task(self._intake(), name="vehicle-intake"))
        self._tasks.append(asyncio.create_task(self._heartbeats(heartbeat_hz), name="companion-heartbeat"))

    async def stop(self) -> None:
        """Cancel the tasks (the transport stays open; close it separately)."""
        await cancel_and_reap(*self._tasks)
        self._tasks.clear()

    def on_camera(self, callback) -> None:
        """Call ``callback(CameraSample)`` for each LANDING_TARGET received."""
        self._camera_listeners.append(callback)

    # -------------------------------------------------------------- intake
    async def _intake(self) -> None:
        # Messages are handled synchronously by the transport listener (in the
        # same event-loop step that reads the datagram, so a waiting control
        # task sees the whole state); this task only empties the receive queue, if the
        # link keeps one (open the link with queue_size=0 to have none).
        while True:
            await asyncio.sleep(0.05)
            while self.link.recv_nowait() is not None:
                pass

    def _on_message(self, msg) -> None:
        try:
            self.handle(msg)
        except Exception as exc:  # a malformed message must never break the link: counted by kind
            self.errors.record("telemetry", exc)

    def _is_vehicle(self, msg) -> bool:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if self.target_system is None:
            return msg.get_type() == "HEARTBEAT" and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID
        return sysid == self.target_system

    def handle(self, msg) -> None:
        """Update the state from one received message (public for tests)."""
        mtype = msg.get_type()
        if not self._is_vehicle(msg):
            return
        now = time.monotonic()
        if mtype == "HEARTBEAT" and msg.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
            return  # another GCS/companion on the same system id
        self.last_rx_monotonic = now
        stream = self._count(msg, now)
        if mtype == "HEARTBEAT":
            self._heartbeat(msg, stream, now)
        if _nonfinite_state(msg):     # a NaN/inf state never replaces the last good one (counted)
            self.nonfinite_telemetry += 1
            return
        take = self._TAKERS.get(mtype)
        if take is not None:
            take(self, msg, now)

    def _heartbeat(self, msg, stream: SequenceTracker, now: float) -> None:
        if self.target_system is None:
            self.target_system = msg.get_srcSystem()
            self.target_component = msg.get_srcComponent()
        tel = self.telemetry
        if self._heartbeat_is_stale(msg, stream, now):
            # e.g. the 1 Hz HEARTBEAT sent just before a mode change, delivered after the one PX4
            # sends on the change: it would read as the vehicle leaving the mode it just entered
            self.stale_heartbeats += 1
        else:
            tel.mode = px4_modes.heartbeat_mode_name(msg.base_mode, msg.custom_mode)
            tel.armed = px4_modes.is_armed(msg.base_mode)
            tel.system_status = msg.system_status
        self.heartbeats += 1
        self.last_heartbeat_monotonic = now
        self._heartbeat_event.set()

    def _local_position(self, msg, now: float) -> None:
        if self.odometry_seen or not self._stamp_taken(msg.time_boot_ms * 1e-3, now):
            return
        tel = self.telemetry
        tel.position = np.array([msg.x, msg.y, msg.z - self.frame_origin_z_m], dtype=float)
        tel.velocity = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        tel.position_t_s = msg.time_boot_ms * 1e-3
        tel.t_s = max(tel.position_t_s, tel.t_s) if math.isfinite(tel.t_s) else tel.position_t_s
        self.last_state_monotonic = now
        self.state_event.set()

    def _attitude(self, msg, now: float) -> None:
        if self.odometry_seen or not self._stamp_taken(msg.time_boot_ms * 1e-3, now):
            return
        tel = self.telemetry
        q = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
        n = np.linalg.norm(q)
        if np.isfinite(n) and n > 0:
            tel.quaternion = q / n
        tel.body_rate = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float)
        tel.attitude_t_s = msg.time_boot_ms * 1e-3
        tel.t_s = max(tel.attitude_t_s, tel.t_s) if math.isfinite(tel.t_s) else tel.attitude_t_s
        self.last_state_monotonic = now
        self.state_event.set()

    def _extended_sys_state(self, msg, now: float) -> None:
        self.telemetry.landed_state = int(msg.landed_state)

    def _home_position(self, msg, now: float) -> None:
        tel = self.telemetry
        home = np.array([msg.x, msg.y, msg.z], dtype=float)
        if np.all(np.isfinite(home)):
            if not np.array_equal(home, tel.home_position_local):
                tel.home_updates += 1
            tel.home_position_local = home

    def _sys_status(self, msg, now: float) -> None:
        tel = self.telemetry
        bit = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
        tel.prearm_reported = tel.prearm_reported or bool(
            (msg.onboard_control_sensors_present | msg.onboard_control_sensors_enabled
             | msg.onboard_control_sensors_health) & bit)
        tel.prearm_ok = bool(msg.onboard_control_sensors_health & bit)

    def _gps_raw(self, msg, now: float) -> None:
        self.telemetry.gps_fix_type = int(msg.fix_type)

    def _autopilot_version_message(self, msg, now: float) -> None:
        self.telemetry.flight_sw_version = int(msg.flight_sw_version)
        self.telemetry.capabilities = int(msg.capabilities)
        self._autopilot_version.set()

    def _highres_imu(self, msg, now: float) -> None:
        tel = self.telemetry
        f = np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float)
        if np.all(np.isfinite(f)):
            tel.acceleration = quat_to_rotation(tel.quaternion) @ f + np.array([0.0, 0.0, self.g])

    def _debug_vect(self, msg, now: float) -> None:
        tel = self.telemetry
        name = msg.name.decode() if isinstance(msg.name, bytes) else str(msg.name)
        name = name.rstrip("\x00")
        v = np.array([msg.x, msg.y, msg.z], dtype=float)
        if name in ("PAYLOAD_P", "PAY_POS"):
            tel.true_payload_position = v
            tel.true_payload_t_s = msg.time_usec * 1e-6
        elif name in ("PAYLOAD_V", "PAY_VEL"):
            tel.true_payload_velocity = v

    def _command_ack(self, msg, now: float) -> None:
        fut = self._acks.get(msg.command)
        if fut is not None and not fut.done() and msg.result != mavlink2.MAV_RESULT_IN_PROGRESS:
            fut.set_result(msg.result)

    def _statustext(self, msg, now: float) -> None:
        text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
        self.statustexts.append(text.rstrip("\x00"))

    #: What each message updates, after the checks of :meth:`handle` (HEARTBEAT is taken before them).
    _TAKERS = {
        "ODOMETRY": lambda self, msg, now: self._odometry(msg, now),
        "LOCAL_POSITION_NED": _local_position,
        "ATTITUDE_QUATERNION": _attitude,
        "EXTENDED_SYS_STATE": _extended_sys_state,
        "HOME_POSITION": _home_position,
        "SYS_STATUS": _sys_status,
        "GPS_RAW_INT": _gps_raw,
        "AUTOPILOT_VERSION": _autopilot_version_message,
        "HIGHRES_IMU": _highres_imu,
        "LANDING_TARGET": lambda self, msg, now: self.camera_message(msg),
        "DEBUG_VECT": _debug_vect,
        "COMMAND_ACK": _command_ack,
        "STATUSTEXT": _statustext,
    }

    def camera_message(self, msg) -> None:
        """Take one LANDING_TARGET, from the vehicle or from a separate payload-camera link (fly --payload-link)."""
        if msg.get_type() != "LANDING_TARGET" or not (math.isfinite(msg.angle_x) and math.isfinite(msg.angle_y)):
            return
        tel = self.telemetry
        s = CameraSample(msg.time_usec * 1e-6, math.tan(msg.angle_x), math.tan(msg.angle_y))
        tel.camera = s
        tel.camera_samples += 1
        for cb in self._camera_listeners:
            cb(s)

    def _odometry(self, msg, now: float) -> None:
        if msg.frame_id not in (mavlink2.MAV_FRAME_LOCAL_NED,):
            return
        q = np.array(msg.q, dtype=float)
        n = np.linalg.norm(q)
        if not (np.isfinite(n) and n > 0):
            return
        q = q / n
        v = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        if msg.child_frame_id == mavlink2.MAV_FRAME_BODY_FRD:
            v = quat_to_rotation(q) @ v
        elif msg.child_frame_id != mavlink2.MAV_FRAME_LOCAL_NED:
            return
        if not self._stamp_taken(msg.time_usec * 1e-6, now):
            return
        tel = self.telemetry
        self.odometry_seen = True
        tel.position = np.array([msg.x, msg.y, msg.z - self.frame_origin_z_m], dtype=float)
        tel.velocity = v
        tel.quaternion = q
        tel.body_rate = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float)
        t = msg.time_usec * 1e-6
        tel.position_t_s = tel.attitude_t_s = tel.t_s = t
        self.last_state_monotonic = now
        self.state_event.set()

    def _stamp_taken(self, t_s: float, now: float) -> bool:
        """Check a state message's stamp against the vehicle's clock (:attr:`timeline`): False for a stamp
        from the future or from far back (counted; its state is not used); on a confirmed clock reset the
        vehicle's time is taken as it now is (it goes back)."""
        verdict = self.timeline.check(t_s, now)
        if verdict in REJECTED:
            return False
        if verdict == "reset":
            self.telemetry.t_s = math.nan      # the next assignment takes the new clock (not max with the old)
        return True

    @property
    def clock_offset_s(self) -> float:
        """Added to the vehicle's time for a clock that never goes back across its resets [s] (0 without one)."""
        return self.timeline.offset_s

    def clock_stats(self) -> dict[str, int]:
        """``telemetry_future_rejected``, ``telemetry_past_rejected``, ``telemetry_clock_resets``,
        ``telemetry_clock_jumps`` (metrics.json, with the ``link_`` prefix)."""
        return self.timeline.stats("telemetry")

    def _heartbeat_is_stale(self, msg, stream: SequenceTracker, now: float) -> bool:
        """True for a HEARTBEAT sent before the last one taken from the same sender.

        MAVLink's 8-bit ``seq`` orders two frames of one stream only while they are less than half a
        cycle apart. So a heartbeat counts as older only when its ``seq`` is behind the last taken
        heartbeat's, fewer than 64 frames of the stream arrived in between, and that heartbeat was
        taken less than ``STALE_HEARTBEAT_WINDOW_S`` ago (a late frame arrives within the link's
        jitter; after an outage the sender's ``seq`` has moved on by an unknown amount); otherwise it
        is taken. A heartbeat is not judged against the stream's other messages: on a jittery link
        most frames arrive after a later one, and the newest heartbeat is still the newest mode.
        """
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        frames = stream.counts.received + stream.counts.duplicated
        seq = msg.get_seq() & 0xFF
        last = self._last_heartbeat.get(key)
        if last is not None:
            last_seq, last_frames, last_t = last
            behind = (seq - last_seq) & 0xFF >= 128 or seq == last_seq
            if behind and frames - last_frames < 64 and now - last_t < STALE_HEARTBEAT_WINDOW_S:
                return True
        self._last_heartbeat[key] = (seq, frames, now)
        return False

    def _count(self, msg, now: float) -> SequenceTracker:
        """Account one frame of its (system, component) stream; returns that stream's tracker."""
        self._rx_times.append(now)
        self.rx_count += 1
        mid = msg.get_msgId()
        self.msg_counts[mid] = self.msg_counts.get(mid, 0) + 1
        # lost, reordered and duplicated counted apart (a late frame is not a loss)
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        tracker = self._seqs.get(key)
        if tracker is None:
            tracker = self._seqs[key] = SequenceTracker()
        tracker.update(msg.get_seq())
        return tracker

    @property
    def rx_lost(self) -> int:
        """Frames from the vehicle lost, over its (system, component) streams (``SequenceTracker``)."""
        return sum(t.counts.lost for t in self._seqs.values())

    @property
    def rx_reordered(self) -> int:
        """Frames from the vehicle that arrived after a later one."""
        return sum(t.counts.reordered for t in self._seqs.values())

    @property
    def rx_duplicated(self) -> int:
        """Frames from the vehicle received twice."""
        return sum(t.counts.duplicated for t in self._seqs.values())

    # ----------------------------------------------------------- quality
    def rx_rate_hz(self, window_s: float = 1.0) -> float:
        """Messages per second received from the vehicle over the last ``window_s`` (wall clock)."""
        now = time.monotonic()
        n = sum(1 for t in self._rx_times if now - t <= window_s)
        return n / window_s

    @property
    def loss_fraction(self) -> float:
        """Fraction of the vehicle's frames lost (from MAVLink sequence-number gaps)."""
        total = self.rx_count + self.rx_lost
        return self.rx_lost / total if total else 0.0

    def silence_s(self) -> float:
        """Wall-clock seconds since the last state message (inf if none yet)."""
        t = self.last_state_monotonic
        return math.inf if not math.isfinite(t) else time.monotonic() - t

    # ------------------------------------------------------------- waiting
    async def wait_heartbeat(self, timeout_s: float = 10.0) -> None:
        """Wait for the vehicle's first heartbeat.

        Raises
        ------
        TimeoutError
            With a message naming the link, after ``timeout_s`` seconds.
        """
        try:
            await asyncio.wait_for(self._heartbeat_event.wait(), timeout_s)
        except asyncio.TimeoutError:
            raise TimeoutError(f"no vehicle heartbeat on {self.link.address} within {timeout_s:g} s") from None

    async def wait_state(self, timeout_s: float = 5.0) -> Telemetry:
        """Wait until position, velocity and attitude have been received."""
        deadline = time.monotonic() + timeout_s
        while not self.telemetry.valid:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no position/attitude telemetry from the vehicle within {timeout_s:g} s "
                                   "(is it streaming LOCAL_POSITION_NED and ATTITUDE_QUATERNION?)")
            self.state_event.clear()
            try:
                await asyncio.wait_for(self.state_event.wait(), remaining)
            except asyncio.TimeoutError:
                pass
        return self.telemetry

    async def wait_mode(self, name: str, timeout_s: float = 2.0) -> bool:
        """Wait until the heartbeat reports mode ``name``; False on timeout."""
        deadline = time.monotonic() + timeout_s
        while self.telemetry.mode != name:
            if time.monotonic() > deadline:
                return False
            self._heartbeat_event.clear()
            try:
                await asyncio.wait_for(self._heartbeat_event.wait(), max(0.0, deadline - time.monotonic()))
            except asyncio.TimeoutError:
                return self.telemetry.mode == name
        return True

    # ----------------------------------------------------------- sending
    async def _heartbeats(self, hz: float) -> None:
        period = 1.0 / hz
        while True:
            self.send_heartbeat()
            await asyncio.sleep(period)

    def send_heartbeat(self) -> None:
        """Send the companion's HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID); with
        ``announce_gcs`` also a MAV_TYPE_GCS one from component MAV_COMP_ID_MISSIONPLANNER."""
        self.link.send(self.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE))
        if self.announce_gcs:
            comp = self.mav.srcComponent
            try:
                self.mav.srcComponent = mavlink2.MAV_COMP_ID_MISSIONPLANNER
                self.link.send(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID,
                                                         0, 0, mavlink2.MAV_STATE_ACTIVE))
            finally:
                self.mav.srcComponent = comp

    def send(self, msg) -> bool:
        """Send a message (non-finite floats are refused by the transport)."""
        return self.link.send(msg)

    def _target(self) -> tuple[int, int]:
        if self.target_system is None:
            raise RuntimeError("no vehicle yet: wait_heartbeat() first")
        return self.target_system, self.target_component or 1

    async def command_long(self, command: int, *params: float, timeout_s: float = 0.5,
                           retries: int = 3, check: bool = True) -> int:
        """Send COMMAND_LONG and await its COMMAND_ACK.

        Parameters
        ----------
        command : int
            MAV_CMD id.
        params : float
            param1..param7 (missing ones are 0).
        timeout_s : float
            Wait per attempt [s]; the command is re-sent with ``confirmation`` + 1.
        retries : int
            Attempts in total.
        check : bool
            Raise :class:`CommandError` unless the result is MAV_RESULT_ACCEPTED.

        Returns
        -------
        int
            The MAV_RESULT.
        """
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError("command_long takes at most 7 params")
        sysid, compid = self._target()
        name = mavlink2.enums["MAV_CMD"][command].name if command in mavlink2.enums["MAV_CMD"] else str(command)
        loop = asyncio.get_running_loop()
        for attempt in range(max(1, retries)):
            fut = loop.create_future()
            self._acks[command] = fut
            self.link.send(self.mav.command_long_encode(sysid, compid, command, attempt, *p))
            try:
                result = await asyncio.wait_for(asyncio.shield(fut), timeout_s)
            except asyncio.TimeoutError:
                continue
            finally:
                if self._acks.get(command) is fut:
                    del self._acks[command]
            if check and result != mavlink2.MAV_RESULT_ACCEPTED:
                rname = mavlink2.enums["MAV_RESULT"][result].name if result in mavlink2.enums["MAV_RESULT"] else result
                raise CommandError(f"{name} refused by the vehicle: {rname}", int(result), command)
            return int(result)
        raise CommandError(f"{name}: no COMMAND_ACK after {max(1, retries)} attempts", None, command)

    async def set_message_interval(self, message_id: int, rate_hz: float, **kw) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: ask for ``message_id`` at ``rate_hz`` (interval in us)."""
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0
        return await self.command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval_us, **kw)

    async def request_autopilot_version(self, timeout_s: float = 1.0) -> bool:
        """MAV_CMD_REQUEST_MESSAGE AUTOPILOT_VERSION (PX4 answers with the message); True once it arrived."""
        if self.telemetry.flight_sw_version is not None:
            return True
        try:
            await self.command_long(mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                    timeout_s=min(0.5, timeout_s), retries=2, check=False)
        except CommandError:
            pass                          # no ACK: a vehicle without the command may still send it
        try:
            await asyncio.wait_for(self._autopilot_version.wait(), timeout_s)
        except asyncio.TimeoutError:
            return False
        return True

    def to_vehicle_frame(self, position_ned) -> np.ndarray:
        """A position of slungload's frame (``frame_origin_z_m``) in the vehicle's local NED frame."""
        p = np.array(position_ned, dtype=float)
        p[2] += self.frame_origin_z_m
        return p

    async def request_telemetry(self, rates_hz: dict[int, float] | None = None) -> dict[str, int]:
        """Request every needed stream; returns message name -> MAV_RESULT (refusals are not fatal).

        One request at a time (each COMMAND_ACK of SET_MESSAGE_INTERVAL carries only the command id, so a
        late ACK of one request would otherwise be taken for the next's)."""
        out = {}
        for mid, hz in (rates_hz or DEFAULT_RATES_HZ).items():
            name = mavlink2.mavlink_map[mid].msgname if mid in mavlink2.mavlink_map else str(mid)
            try:
                out[name] = await self.set_message_interval(mid, hz, check=False)
            except CommandError:
                out[name] = -1
            if out[name] == mavlink2.MAV_RESULT_ACCEPTED:
                self.requested_rates_hz[mid] = float(hz)
        return out

    async def set_mode(self, name: str, timeout_s: float = 0.5, retries: int = 3) -> None:
        """MAV_CMD_DO_SET_MODE with the PX4 custom mode of ``name`` ("OFFBOARD", "HOLD", "LAND").

        Raises
        ------
        CommandError
            When the vehicle refuses or never acknowledges.
        """
        main, sub = px4_modes.mode_from_name(name)
        await self.command_long(mavlink2.MAV_CMD_DO_SET_MODE, px4_modes.BASE_MODE_CUSTOM, main, sub,
                                timeout_s=timeout_s, retries=retries)

    async def arm(self, arm: bool = True, timeout_s: float = 0.5) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM."""
        await self.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0, timeout_s=timeout_s)
