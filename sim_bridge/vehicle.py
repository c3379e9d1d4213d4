"""The simulated slung-load vehicle as a PX4-like MAVLink system (``slungload serve``, ``hitl``).

:class:`SimVehicle` couples the plant (``sim_bridge.plant``), the emulated
autopilot (``sim_bridge.autopilot``), the payload camera (``sim_bridge.camera``)
and MAVLink links (``companion.mavlink.transport``). It identifies itself as
system 1 / component 1 (MAV_COMP_ID_AUTOPILOT1), a MAV_TYPE_QUADROTOR running
MAV_AUTOPILOT_PX4, and talks on one or more links at once (by default the two
PX4 SITL links: offboard API on udp 14540 sent from 14580, ground station on
udp 14550 sent from 18570).

Start of a flight: airborne, armed, HOLD, at ``altitude_m`` above home (NED
z = -altitude) with the payload hanging at rest (Algorithm 3 hover settling),
like the thesis's flights that begin from a manually reached hover (sec. 5.1).

Clock: ``speed`` times real time (default 1), or ``lockstep=True``, where the
vehicle only advances when :meth:`SimVehicle.advance` is awaited (tests).

Evaluation channel (never for control): the true payload position and
velocity (NED, m and m/s) as DEBUG_VECT named :data:`PAYLOAD_POSITION_NAME`
and :data:`PAYLOAD_VELOCITY_NAME`, default 50 Hz (message id 250 for
SET_MESSAGE_INTERVAL); ``time_usec`` is vehicle time since boot.
"""
from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.frames import quat_to_euler, quat_to_rotation
from companion.mavlink import output_mapping, px4_modes
from companion.mavlink.transport import MavlinkLink, open_link
from companion.params import VehicleParams
from sim_bridge.autopilot import (
    SEV_CRITICAL, SEV_INFO, SEV_WARNING, EmulatedAutopilot, SetpointRejected,
    decode_actuator_target, decode_attitude_target, decode_position_target,
)
from sim_bridge.params_px4 import ParamStore, decode_param_value

#: DEBUG_VECT names of the true payload state (evaluation only).
PAYLOAD_POSITION_NAME = "PAYLOAD_P"
PAYLOAD_VELOCITY_NAME = "PAYLOAD_V"

#: PX4 SITL's links: offboard API (MAVSDK/MAVROS) and ground station.
DEFAULT_OFFBOARD_URL = "udpout://127.0.0.1:14540?local_port=14580"
DEFAULT_GCS_URL = "udpout://127.0.0.1:14550?local_port=18570"

#: PX4 SITL's default home (Zurich), used to publish global positions.
DEFAULT_HOME = (47.397742, 8.545594, 488.0)

#: Emulated firmware version (PX4 v1.13.3 official: the last with SET_ACTUATOR_CONTROL_TARGET).
FLIGHT_SW_VERSION = (1 << 24) | (13 << 16) | (3 << 8) | 255
CAPABILITIES = (mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)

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
}

#: Hover time before boot that settles the autopilot's integrators [s].
PREBOOT_HOVER_S = 6.0

_MAG_NED_GAUSS = np.array([0.21, 0.015, 0.43])   # earth field near the default home
_E3 = np.array([0.0, 0.0, 1.0])
_EARTH_RADIUS_M = 6378137.0


@dataclass(frozen=True)
class VehicleConfig:
    """How the simulated vehicle is run and connected.

    Parameters
    ----------
    links : tuple of str
        Transport URLs (``companion.mavlink.transport``); telemetry goes to all.
    altitude_m : float
        Start altitude of the quadrotor above home [m].
    speed : float
        Simulation speed relative to real time (ignored in lockstep).
    lockstep : bool
        Advance only in :meth:`SimVehicle.advance` (for in-process tests).
    rate_hz : float
        Autopilot / physics tick rate [Hz].
    signing_key : bytes or None
        MAVLink 2 signing key for every link.
    system_id, component_id : int
    home : (lat_deg, lon_deg, alt_m)
    camera_rate_hz, camera_noise_std_tan, camera_dropout_probability : float
        Start values of SLG_CAM_RATE, SLG_CAM_NOISE, SLG_CAM_DROP.
    camera_seed : int
    payload_relative_velocity_m_s : (3,) floats
        Initial swing disturbance ``v^p - v^q`` [m/s] (thesis Sim. 1 uses [4, 0, 0]).
    quad_velocity_m_s : (3,) floats
        Initial quadrotor velocity ``v^q_0`` [m/s] (thesis Sim. 2 uses [6, 0, 0]).
    initial_state_on_offboard : bool
        False (default): the two velocities above are the state at boot.
        True: the vehicle boots hovering at rest and applies them as a *scenario
        start* when OFFBOARD is first entered (:meth:`SimVehicle.arm_scenario_start`),
        so that a companion flies a thesis scenario from its initial state.
    scenario_start_at_camera_frame : bool
        With ``initial_state_on_offboard``: apply the start state at a camera
        frame instant (a multiple of 1 / SLG_CAM_RATE), as ``slungload sim``
        starts its camera at t = 0.
    params : mapping
        Further parameter start values (e.g. ``{"COM_OF_LOSS_T": 0.5}``).
    plant_config : PlantConfig or None
    gains_path : path or None
        Controller gains of the emulated autopilot (Table 3.2 if None).
    tlog_path : path or None
        tlog of the first link.
    rates_hz : mapping or None
        Overrides of :data:`DEFAULT_RATES_HZ`.
    """

    links: tuple[str, ...] = (DEFAULT_OFFBOARD_URL, DEFAULT_GCS_URL)
    altitude_m: float = 10.0
    speed: float = 1.0
    lockstep: bool = False
    rate_hz: float = 100.0
    signing_key: bytes | None = None
    system_id: int = 1
    component_id: int = mavlink2.MAV_COMP_ID_AUTOPILOT1
    home: tuple[float, float, float] = DEFAULT_HOME
    camera_rate_hz: float = 50.0
    camera_noise_std_tan: float = 0.0
    camera_dropout_probability: float = 0.0
    camera_seed: int = 0
    payload_relative_velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quad_velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_state_on_offboard: bool = False
    scenario_start_at_camera_frame: bool = True
    params: Mapping[str, float] = field(default_factory=dict)
    plant_config: Any = None
    gains_path: str | None = None
    tlog_path: str | None = None
    rates_hz: Mapping[str, float] | None = None

    def __post_init__(self):
        if isinstance(self.links, str):
            object.__setattr__(self, "links", (self.links,))
        for name in ("altitude_m", "speed", "rate_hz"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"VehicleConfig.{name} must be a positive number, got {v!r}")
        if self.altitude_m > 1000:
            raise ValueError("VehicleConfig.altitude_m must be <= 1000 m")
        for name in ("payload_relative_velocity_m_s", "quad_velocity_m_s"):
            object.__setattr__(self, name, _finite3(getattr(self, name), f"VehicleConfig.{name}"))


class _LinkState:
    """Per-link telemetry schedule (PX4 keeps message intervals per link)."""

    def __init__(self, link: MavlinkLink, rates_hz: Mapping[str, float]):
        self.link = link
        self.interval_s: dict[str, float | None] = {
            k: (1.0 / v if v > 0 else None) for k, v in rates_hz.items()}
        self.next_due: dict[str, float] = {k: 0.0 for k in rates_hz}


class _Battery:
    """3S LiPo of 2250 mAh (thesis sec. 5.2) drained by the rotors' shaft power.

    Shaft power per rotor is ``k_q Omega^2 * Omega * 2 pi / 60`` (eq. (5.12));
    the electrical power assumes a combined motor+ESC efficiency of 0.6 (an
    assumption, not a thesis value). Cell voltage falls linearly from 4.2 V
    to 3.5 V with the charge used.
    """

    CELLS = 3
    CAPACITY_MAH = 2250.0
    EFFICIENCY = 0.6

    def __init__(self):
        self.used_mah = 0.0
        self.current_a = 0.0

    @property
    def remaining(self) -> float:
        return max(0.0, 1.0 - self.used_mah / self.CAPACITY_MAH)

    @property
    def voltage_v(self) -> float:
        return self.CELLS * (3.5 + 0.7 * self.remaining)

    def update(self, dt: float, rpm: np.ndarray, vehicle: VehicleParams) -> None:
        omega = np.asarray(rpm, dtype=float) * (2.0 * math.pi / 60.0)
        p_shaft = float(np.sum(vehicle.k_q_Nm_per_rpm2 * np.asarray(rpm) ** 2 * omega))
        self.current_a = p_shaft / self.EFFICIENCY / self.voltage_v
        self.used_mah += self.current_a * dt / 3.6


class SimVehicle:
    """The slung-load plant as a PX4-like vehicle on MAVLink.

    Parameters
    ----------
    vehicle : VehicleParams, path or None
        Vehicle file (Table 3.1 Pelican if None).
    config : VehicleConfig, optional

    Usage
    -----
    ::

        v = SimVehicle(config=VehicleConfig(links=("udpout://127.0.0.1:14540?local_port=14580",)))
        await v.start()          # real time (or config.lockstep and ``await v.advance(2.0)``)
        ...
        await v.stop()

    Attributes
    ----------
    time_s : float          vehicle time since boot [s]
    plant : sim_bridge.plant.Plant
    autopilot : EmulatedAutopilot
    params : ParamStore
    links : list of MavlinkLink (after start)
    counters : dict         command / setpoint / error counters (see docs/sim_bridge.md)
    scenario_start_t_s : float or None
        Vehicle time at which an armed scenario start was applied (the time
        stamp of the first telemetry showing it); None before.
    """

    def __init__(self, vehicle: VehicleParams | str | Path | None = None, config: VehicleConfig | None = None):
        from sim_bridge.plant import Plant
        from companion.control.gains import ControllerGains

        if not isinstance(vehicle, VehicleParams):
            vehicle = VehicleParams.from_toml(vehicle)
        self.vehicle = vehicle
        self.config = config if config is not None else VehicleConfig()
        cfg = self.config
        self.params = ParamStore({"SLG_CAM_RATE": cfg.camera_rate_hz, "SLG_CAM_NOISE": cfg.camera_noise_std_tan,
                                  "SLG_CAM_DROP": cfg.camera_dropout_probability, **dict(cfg.params)})
        self.plant = Plant(vehicle, cfg.plant_config)
        gains = ControllerGains.from_toml(cfg.gains_path)
        self.autopilot = EmulatedAutopilot(vehicle, self.params, gains, rate_hz=cfg.rate_hz)
        rates = dict(DEFAULT_RATES_HZ)
        rates.update(cfg.rates_hz or {})
        unknown = set(rates) - set(DEFAULT_RATES_HZ)
        if unknown:
            raise ValueError(f"VehicleConfig.rates_hz: unknown messages {sorted(unknown)}")
        self._rates = rates
        self.dt = 1.0 / cfg.rate_hz
        self.time_s = 0.0
        self.tick_count = 0
        self.links: list[MavlinkLink] = []
        self._link_states: list[_LinkState] = []
        self._tasks: list[asyncio.Task] = []
        self._running = False
        self._stopped: asyncio.Event | None = None
        self.counters = {"commands": 0, "commands_unsupported": 0, "ignored_other_target": 0,
                         "setpoints_rejected": 0, "handler_errors": 0, "overruns": 0, "plant_errors": 0,
                         "tick_errors": 0, "telemetry_errors": 0}
        self.last_reject_reason = ""   # why the last setpoint was rejected
        self.last_error = ""           # the last internal error (handler, autopilot, telemetry)
        self.battery = _Battery()
        self._accel = np.zeros(3)
        self._rpm_cmd = np.asarray(self.plant.hover_rpm(), dtype=float)
        self._camera = None
        self._camera_key = None
        self._listeners: list[Callable[[Any, MavlinkLink], None]] = []
        self._tick_hooks: list[Callable[["SimVehicle"], None]] = []
        self.statustexts: list[tuple[float, int, str]] = []
        self.mode_history: list[tuple[float, str]] = []
        self._scenario_start: dict | None = None
        self.scenario_start_t_s: float | None = None
        self.reset()

    # --------------------------------------------------------------- lifecycle
    def reset(self) -> None:
        """Start state: airborne, armed, HOLD at ``altitude_m``, payload at rest."""
        cfg = self.config
        start = (0.0, 0.0, -float(cfg.altitude_m))
        # warm up the autopilot's integrators (its model mass is 0.9 of the truth, sec. 3.4.3)
        # by hovering before boot, so that the vehicle really holds its altitude from t = 0
        self.plant.reset(quad_position=start)
        self.autopilot.reset(0.0, self.plant.state, armed=True)
        n = int(round(PREBOOT_HOVER_S * cfg.rate_hz))
        for k in range(n):
            rpm, _ = self.autopilot.update(k * self.dt, self.plant.state)
            self.plant.step(self.dt, rpm)
        pc = self.autopilot.position_controller
        e_pos, e_att = list(pc.position.e_int), list(pc.attitude.e_i)
        if cfg.initial_state_on_offboard:
            self.plant.reset(quad_position=start)
            self.arm_scenario_start(cfg.quad_velocity_m_s, cfg.payload_relative_velocity_m_s,
                                    at_camera_frame=cfg.scenario_start_at_camera_frame)
        else:
            self.plant.reset(quad_position=start, quad_velocity=cfg.quad_velocity_m_s,
                             payload_relative_velocity=cfg.payload_relative_velocity_m_s)
        self.autopilot.reset(0.0, self.plant.state, armed=True)
        pc.position.e_int, pc.attitude.e_i = e_pos, e_att
        self.autopilot._t_prev = None
        self.time_s = 0.0
        self.mode_history.append((self.time_s, self.autopilot.mode))
        self._v_prev = np.array(self.plant.state.quad_velocity)

    def arm_scenario_start(self, quad_velocity=(0.0, 0.0, 0.0), payload_relative_velocity=(0.0, 0.0, 0.0),
                           at_camera_frame: bool = True) -> None:
        """Start a scenario's initial state when OFFBOARD is next entered.

        The vehicle keeps flying as it is (normally hovering in HOLD) until its
        first tick in OFFBOARD. From then on, after the physics step of the
        first tick that ends on a camera frame instant (``k / SLG_CAM_RATE``;
        any tick if ``at_camera_frame`` is False), the plant is re-initialised
        by Algorithm 3 (``Plant.reset``): quadrotor at its current position,
        level, with velocity ``quad_velocity``; the payload at its settled
        hover offset with velocity ``quad_velocity + payload_relative_velocity``.
        That happens before the tick's telemetry goes out, so the first state
        a companion sees after it is exactly the scenario's ``t = 0`` state;
        its vehicle time is then in :attr:`scenario_start_t_s`. The autopilot
        is not reset (in OFFBOARD the companion's commands fly the vehicle).

        Parameters
        ----------
        quad_velocity : (3,) floats
            ``v^q_0`` [m/s], NED (thesis Sim. 2: [6, 0, 0]).
        payload_relative_velocity : (3,) floats
            ``v^p_0 - v^q_0`` [m/s], NED (thesis Sim. 1: [4, 0, 0]).
        at_camera_frame : bool
            Align the start with a camera frame (as ``slungload sim`` does).

        Raises
        ------
        ValueError
            A velocity that is not 3 finite numbers.
        """
        self._scenario_start = {
            "quad_velocity": _finite3(quad_velocity, "quad_velocity"),
            "payload_relative_velocity": _finite3(payload_relative_velocity, "payload_relative_velocity"),
            "at_camera_frame": bool(at_camera_frame), "due": False}
        self.scenario_start_t_s = None

    def _apply_scenario_start(self, t_next: float) -> bool:
        """After a tick's physics step ending at ``t_next``: apply a due scenario start (True if applied)."""
        st = self._scenario_start
        if st is None or not st["due"]:
            return False
        if st["at_camera_frame"]:
            frames = t_next * float(self.params["SLG_CAM_RATE"])
            if abs(frames - round(frames)) >= 1e-6:
                return False
        self._scenario_start = None
        r = np.array(self.plant.state.quad_position)
        self.plant.reset(quad_position=r, quad_velocity=st["quad_velocity"],
                         payload_relative_velocity=st["payload_relative_velocity"])
        self.scenario_start_t_s = t_next
        return True

    async def start(self) -> None:
        """Open the links and (unless lockstep) start the real-time loop."""
        if self._running:
            return
        self._stopped = asyncio.Event()
        cfg = self.config
        try:
            for i, url in enumerate(cfg.links):
                link = await open_link(url, source_system=cfg.system_id, source_component=cfg.component_id,
                                       signing_key=cfg.signing_key, queue_size=0,
                                       tlog_path=cfg.tlog_path if i == 0 else None)
                link.add_listener(lambda msg, link=link: self._on_message(msg, link))
                self.links.append(link)
                self._link_states.append(_LinkState(link, self._rates))
        except BaseException:
            for link in self.links:
                link.close()
            self.links.clear()
            self._link_states.clear()
            raise
        self._running = True
        self._send_telemetry(force_heartbeat=True)
        if not cfg.lockstep:
            self._tasks.append(asyncio.create_task(self._realtime_loop()))

    async def stop(self) -> None:
        """Stop the loop and close the links (idempotent)."""
        self._running = False
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            try:
                await t
            except (asyncio.CancelledError, Exception):
                pass
        self._tasks.clear()
        for link in self.links:
            link.close()
        if self._stopped is not None:
            self._stopped.set()

    async def run(self) -> None:
        """start() and wait until stop() is called (or the task is cancelled)."""
        await self.start()
        try:
            await self._stopped.wait()
        finally:
            await self.stop()

    async def __aenter__(self):
        await self.start()
        return self

    async def __aexit__(self, *exc):
        await self.stop()

    def add_listener(self, callback: Callable[[Any, MavlinkLink], None]) -> None:
        """Call ``callback(msg, link)`` for every accepted incoming message (for tests and logging)."""
        self._listeners.append(callback)

    def add_tick_hook(self, callback: Callable[["SimVehicle"], None]) -> None:
        """Call ``callback(vehicle)`` after each tick's telemetry (e.g. the rendered camera's frames)."""
        self._tick_hooks.append(callback)

    # ------------------------------------------------------------------ clocks
    async def advance(self, seconds: float) -> None:
        """Lockstep: run ``seconds`` of vehicle time, letting the event loop deliver messages each tick."""
        if not self.config.lockstep:
            raise RuntimeError("advance() is for lockstep mode (VehicleConfig(lockstep=True))")
        n = int(round(float(seconds) / self.dt))
        for _ in range(n):
            await asyncio.sleep(0)
            self._tick()
        await asyncio.sleep(0)

    async def run_until(self, predicate: Callable[["SimVehicle"], bool], timeout_s: float) -> bool:
        """Lockstep: advance tick by tick until ``predicate(self)`` or ``timeout_s`` of vehicle time."""
        if not self.config.lockstep:
            raise RuntimeError("run_until() is for lockstep mode")
        end = self.time_s + float(timeout_s)
        while self.time_s < end - 1e-12:
            await asyncio.sleep(0)
            self._tick()
            if predicate(self):
                return True
        return bool(predicate(self))

    async def _realtime_loop(self) -> None:
        loop = asyncio.get_running_loop()
        speed = float(self.config.speed)
        wall0, sim0 = loop.time(), self.time_s
        max_catchup = 20
        while self._running:
            target = sim0 + speed * (loop.time() - wall0)
            n = 0
            while self.time_s + 0.5 * self.dt <= target and n < max_catchup:
                self._tick()
                n += 1
            if target - self.time_s > 0.25 * speed + 5 * self.dt:
                # cannot keep up: drop the backlog instead of spiralling
                self.counters["overruns"] += 1
                wall0, sim0 = loop.time(), self.time_s
            next_wall = wall0 + (self.time_s + self.dt - sim0) / speed
            await asyncio.sleep(max(0.0, next_wall - loop.time()))

    # -------------------------------------------------------------------- tick
    def _tick(self) -> None:
        ap = self.autopilot
        t = self.time_s
        state = self.plant.state
        mode_before, armed_before = ap.mode, ap.armed
        if ap.takeoff_from_ground:
            # no contact model: restart from a hover at the landing spot
            ap.takeoff_from_ground = False
            self.plant.reset(quad_position=np.array(state.quad_position))
            state = self.plant.state
        try:
            rpm, events = ap.update(t, state)
        except Exception as exc:  # a controller bug must not stop the vehicle: hold the last command
            self.counters["tick_errors"] += 1
            self.last_error = f"autopilot error: {exc!r}"
            rpm, events = self._rpm_cmd, []
        st = self._scenario_start
        if st is not None and not st["due"] and mode_before == "OFFBOARD":
            st["due"] = True              # OFFBOARD was accepted since the last tick
        restarted = False
        if not ap.landed:
            try:
                self.plant.step(self.dt, rpm)
                v_stepped = np.array(self.plant.state.quad_velocity)
                restarted = self._apply_scenario_start(round(t + self.dt, 9))
            except (RuntimeError, ValueError) as exc:
                self.counters["plant_errors"] += 1
                ap.landed, ap.armed = True, False
                events.append(_event(SEV_CRITICAL, f"Simulation stopped: {exc}"[:200]))
        self._rpm_cmd = np.asarray(rpm, dtype=float)
        self.battery.update(self.dt, self._rpm_cmd if ap.armed else np.zeros(4), self.vehicle)
        self.time_s = round(t + self.dt, 9)
        self.tick_count += 1
        new_state = self.plant.state
        v = np.asarray(new_state.quad_velocity)
        if ap.landed:
            self._accel = np.zeros(3)
        else:   # a scenario start is a re-initialisation, not an acceleration: the IMU sees the step
            self._accel = ((v_stepped if restarted else v) - self._v_prev) / self.dt
        self._v_prev = v.copy()
        for ev in events:
            self.statustext(ev.severity, ev.text)
        changed = ap.mode != mode_before or ap.armed != armed_before
        if ap.mode != mode_before:
            self.mode_history.append((self.time_s, ap.mode))
        if self._running:
            if changed:   # announce mode/arming changes at once, not at the next 1 Hz heartbeat
                for ls in self._link_states:
                    self._send_one(ls.link, "HEARTBEAT")
            self._send_telemetry()
            self._send_camera()
            for hook in self._tick_hooks:
                hook(self)

    # --------------------------------------------------------------- receiving
    def _targets_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, self.config.system_id) or tc not in (0, self.config.component_id):
            self.counters["ignored_other_target"] += 1
            return False
        return True

    def _on_message(self, msg, link: MavlinkLink) -> None:
        try:
            self._handle(msg, link)
        except Exception as exc:  # a bug must not kill the link; count and report it
            self.counters["handler_errors"] += 1
            self.last_error = f"handler {msg.get_type()}: {exc!r}"
        for cb in self._listeners:
            try:
                cb(msg, link)
            except Exception:
                pass

    def _handle(self, msg, link: MavlinkLink) -> None:
        t = msg.get_type()
        if t == "SET_POSITION_TARGET_LOCAL_NED":
            if self._targets_us(msg):
                self._setpoint(lambda: decode_position_target(msg))
        elif t == "SET_ATTITUDE_TARGET":
            if self._targets_us(msg):
                self._setpoint(lambda: decode_attitude_target(msg))
        elif t == "SET_ACTUATOR_CONTROL_TARGET":
            if self._targets_us(msg):
                self._setpoint(lambda: decode_actuator_target(msg, self.vehicle))
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            if self._targets_us(msg):
                self._command(msg, link)
        elif t == "PARAM_REQUEST_LIST":
            if self._targets_us(msg):
                for name in self.params.names:
                    link.send(link.mav.param_value_encode(*self.params.param_value_fields(name)))
        elif t == "PARAM_REQUEST_READ":
            if self._targets_us(msg):
                name = self._param_name(msg.param_id, msg.param_index)
                if name is not None:
                    link.send(link.mav.param_value_encode(*self.params.param_value_fields(name)))
        elif t == "PARAM_SET":
            if self._targets_us(msg):
                self._param_set(msg, link)
        elif t == "TIMESYNC":
            if msg.tc1 == 0:
                link.send(link.mav.timesync_encode(int(round(self.time_s * 1e9)), msg.ts1))
        elif t == "PING":
            if msg.target_system == 0 and msg.target_component == 0:   # a request: answer it
                link.send(link.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))
        elif t == "MISSION_REQUEST_LIST":
            if self._targets_us(msg):   # no mission storage: an empty list (ground stations ask at connect)
                link.send(link.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                                        msg.mission_type))
        elif t == "MISSION_COUNT":
            if self._targets_us(msg):
                link.send(link.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                      mavlink2.MAV_MISSION_UNSUPPORTED, msg.mission_type))

    def _setpoint(self, decode: Callable[[], Any]) -> None:
        try:
            sp = decode()
        except SetpointRejected as exc:
            self.counters["setpoints_rejected"] += 1
            self.autopilot.reject_setpoint()
            self.last_reject_reason = str(exc)
            return
        self.autopilot.accept_setpoint(self.time_s, sp)

    def _param_name(self, raw_id, index: int) -> str | None:
        if index is not None and 0 <= index < len(self.params):
            return self.params.names[index]
        name = raw_id.decode("ascii", "replace") if isinstance(raw_id, (bytes, bytearray)) else str(raw_id)
        name = name.rstrip("\x00")
        return name if name in self.params.specs else None

    def _param_set(self, msg, link: MavlinkLink) -> None:
        name = self._param_name(msg.param_id, -1)
        if name is None:
            self.statustext(SEV_WARNING, f"Unknown parameter {msg.param_id!r}"[:50], link)
            return
        spec = self.params.specs[name]
        try:
            if msg.param_type not in (spec.type, 0):
                raise ValueError(f"parameter {name}: wrong type {msg.param_type}")
            self.params.set(name, decode_param_value(msg.param_value, spec.type))
        except ValueError as exc:
            self.statustext(SEV_WARNING, str(exc)[:50], link)
        # PX4 answers a set (accepted or not) with the current value, on all links
        fields = self.params.param_value_fields(name)
        for ls in self._link_states:
            ls.link.send(ls.link.mav.param_value_encode(*fields))

    # ---------------------------------------------------------------- commands
    def _ack(self, link: MavlinkLink, msg, result: int) -> None:
        link.send(link.mav.command_ack_encode(msg.command, result, 0, 0,
                                              msg.get_srcSystem(), msg.get_srcComponent()))

    def _command(self, msg, link: MavlinkLink) -> None:
        self.counters["commands"] += 1
        c = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        p5, p6, p7 = (msg.x, msg.y, msg.z) if msg.get_type() == "COMMAND_INT" else (msg.param5, msg.param6, msg.param7)
        ap, state, now = self.autopilot, self.plant.state, self.time_s
        text = ""
        mode_before, armed_before = ap.mode, ap.armed
        after: Callable[[], None] | None = None
        if c == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]) or p[0] not in (0.0, 1.0):
                result = mavlink2.MAV_RESULT_DENIED
            else:
                result, text = ap.arm(p[0] == 1.0, p[1] == 21196.0, now, state)
        elif c == mavlink2.MAV_CMD_DO_SET_MODE:
            base = int(p[0]) if math.isfinite(p[0]) else 0
            if not base & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or not all(math.isfinite(x) for x in p[1:3]):
                result, text = mavlink2.MAV_RESULT_DENIED, "Only PX4 custom modes are supported"
            else:
                name = px4_modes.mode_name(int(p[1]), int(p[2]))
                result, text = ap.request_mode(name, now, state)
        elif c == mavlink2.MAV_CMD_NAV_TAKEOFF:
            rel = p7 - self.config.home[2] if math.isfinite(p7) else math.nan
            result, text = ap.takeoff(rel, now, state)
        elif c == mavlink2.MAV_CMD_NAV_LAND:
            result, text = ap.land(now, state)
        elif c == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(link, p[0], p[1])
        elif c == mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = _msg_name(p[0])
            if name in self._rates:
                ls = self._link_state(link)
                iv = ls.interval_s.get(name)
                result = mavlink2.MAV_RESULT_ACCEPTED
                after = lambda: link.send(link.mav.message_interval_encode(  # noqa: E731
                    int(p[0]), -1 if iv is None else int(round(iv * 1e6))))
            else:
                result = mavlink2.MAV_RESULT_UNSUPPORTED
        elif c == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            name = _msg_name(p[0])
            build = self._builder(name) if name else None
            if build is None:
                result = mavlink2.MAV_RESULT_UNSUPPORTED
            else:
                result = mavlink2.MAV_RESULT_ACCEPTED
                after = lambda: self._send_one(link, name)  # noqa: E731
        elif c == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = mavlink2.MAV_RESULT_ACCEPTED
            after = lambda: self._send_one(link, "AUTOPILOT_VERSION")  # noqa: E731
        elif c == mavlink2.MAV_CMD_GET_HOME_POSITION:
            result = mavlink2.MAV_RESULT_ACCEPTED
            after = lambda: self._send_one(link, "HOME_POSITION")  # noqa: E731
        else:
            self.counters["commands_unsupported"] += 1
            result = mavlink2.MAV_RESULT_UNSUPPORTED
        self._ack(link, msg, result)
        if after is not None:
            after()
        if text:
            self.statustext(SEV_INFO if result == mavlink2.MAV_RESULT_ACCEPTED else SEV_WARNING, text)
        if ap.mode != mode_before:
            self.mode_history.append((self.time_s, ap.mode))
        if (ap.mode != mode_before or ap.armed != armed_before) and self._running:
            for ls in self._link_states:
                self._send_one(ls.link, "HEARTBEAT")

    def _link_state(self, link: MavlinkLink) -> _LinkState:
        for ls in self._link_states:
            if ls.link is link:
                return ls
        raise KeyError("unknown link")

    def _set_interval(self, link: MavlinkLink, msg_id: float, interval_us: float) -> int:
        name = _msg_name(msg_id)
        if name not in self._rates or not math.isfinite(interval_us):
            return mavlink2.MAV_RESULT_UNSUPPORTED if name not in self._rates else mavlink2.MAV_RESULT_DENIED
        ls = self._link_state(link)
        if interval_us == -1:
            ls.interval_s[name] = None
        elif interval_us == 0:
            r = self._rates[name]
            ls.interval_s[name] = 1.0 / r if r > 0 else None
        elif interval_us > 0:
            ls.interval_s[name] = max(interval_us * 1e-6, self.dt)
            ls.next_due[name] = self.time_s
        else:
            return mavlink2.MAV_RESULT_DENIED
        return mavlink2.MAV_RESULT_ACCEPTED

    # --------------------------------------------------------------- telemetry
    def statustext(self, severity: int, text: str, link: MavlinkLink | None = None) -> None:
        """Send STATUSTEXT (chunked at 50 characters) to ``link`` or all links; also kept in ``statustexts``."""
        self.statustexts.append((self.time_s, severity, text))
        if not self._running:
            return
        data = text.encode("ascii", "replace")
        chunks = [data[i:i + 50] for i in range(0, max(len(data), 1), 50)]
        sid = (len(self.statustexts) % 65535) + 1 if len(chunks) > 1 else 0
        targets = [link] if link is not None else [ls.link for ls in self._link_states]
        for lk in targets:
            for k, ch in enumerate(chunks):
                lk.send(lk.mav.statustext_encode(severity, ch, sid, k))

    def _send_telemetry(self, force_heartbeat: bool = False) -> None:
        t = self.time_s
        for ls in self._link_states:
            for name, iv in ls.interval_s.items():
                if iv is None:
                    continue
                if t + 1e-9 >= ls.next_due[name] or (force_heartbeat and name == "HEARTBEAT"):
                    self._send_one(ls.link, name)
                    nd = ls.next_due[name] + iv
                    ls.next_due[name] = nd if nd > t else t + iv

    def _send_one(self, link: MavlinkLink, name: str) -> None:
        build = self._builder(name)
        if build is None:
            return
        try:
            msgs = build(link.mav)
        except Exception as exc:
            self.counters["telemetry_errors"] += 1
            self.last_error = f"telemetry {name}: {exc!r}"
            return
        for m in (msgs if isinstance(msgs, list) else [msgs]):
            link.send(m, allow_nonfinite=(name == "ODOMETRY"))

    def _builder(self, name: str | None):
        return getattr(self, "_msg_" + name.lower(), None) if name else None

    def _send_camera(self) -> None:
        key = (self.params["SLG_CAM_RATE"], self.params["SLG_CAM_NOISE"], self.params["SLG_CAM_DROP"])
        if self._camera is None or key != self._camera_key:
            from sim_bridge.camera import CameraModel
            self._camera = CameraModel(self.vehicle, rate_hz=key[0], noise_std_tan=key[1],
                                       dropout_probability=key[2], seed=self.config.camera_seed)
            self._camera_key = key
        if self.autopilot.landed:
            return
        obs = self._camera.observe(self.time_s, self.plant.state)
        if obs is None:
            return
        tx, ty = obs
        for ls in self._link_states:
            m = ls.link.mav.landing_target_encode(self._boot_us(), 0, mavlink2.MAV_FRAME_BODY_FRD,
                                                  math.atan(tx), math.atan(ty), 0.0, 0.0, 0.0)
            ls.link.send(m)

    # message builders: one per telemetry message, named _msg_<name>
    def _boot_us(self) -> int:
        """Vehicle time since boot [us], rounded (``int()`` would truncate 2.01 s to 2009999 us)."""
        return int(round(self.time_s * 1e6))

    def _boot_ms(self) -> int:
        """Vehicle time since boot [ms] for ``time_boot_ms``, rounded, wrapped at 2^32."""
        return int(round(self.time_s * 1e3)) & 0xFFFFFFFF

    def _msg_heartbeat(self, mav):
        ap = self.autopilot
        main, sub = px4_modes.mode_from_name(ap.mode)
        base = px4_modes.BASE_MODE_CUSTOM | (px4_modes.BASE_MODE_ARMED if ap.armed else 0)
        if ap.armed:
            status = mavlink2.MAV_STATE_ACTIVE
        else:
            status = mavlink2.MAV_STATE_STANDBY
        return mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, base,
                                    px4_modes.encode_custom_mode(main, sub), status)

    def _msg_sys_status(self, mav):
        S = mavlink2
        sensors = (S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | S.MAV_SYS_STATUS_SENSOR_3D_MAG | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_SENSOR_VISION_POSITION
                   | S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                   | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                   | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                   | S.MAV_SYS_STATUS_AHRS | S.MAV_SYS_STATUS_SENSOR_BATTERY | S.MAV_SYS_STATUS_PREARM_CHECK)
        healthy = sensors
        if self.counters["plant_errors"]:
            healthy &= ~(S.MAV_SYS_STATUS_PREARM_CHECK | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
        b = self.battery
        load = 0
        return mav.sys_status_encode(sensors, sensors, healthy, load, int(b.voltage_v * 1000),
                                     int(min(b.current_a * 100, 32767)), int(round(b.remaining * 100)),
                                     0, 0, 0, 0, 0, 0)

    def _msg_extended_sys_state(self, mav):
        return mav.extended_sys_state_encode(mavlink2.MAV_VTOL_STATE_UNDEFINED, self.autopilot.landed_state)

    def _global(self, x: float, y: float, z: float) -> tuple[int, int, int]:
        lat0, lon0, alt0 = self.config.home
        lat = lat0 + math.degrees(x / _EARTH_RADIUS_M)
        lon = lon0 + math.degrees(y / (_EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((alt0 - z) * 1000))

    def _msg_home_position(self, mav):
        lat, lon, alt = self._global(0.0, 0.0, 0.0)
        return mav.home_position_encode(lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                        self._boot_us())

    def _msg_battery_status(self, mav):
        b = self.battery
        cell_mv = int(b.voltage_v / b.CELLS * 1000)
        volts = [cell_mv] * b.CELLS + [65535] * 7
        return mav.battery_status_encode(0, mavlink2.MAV_BATTERY_FUNCTION_ALL, mavlink2.MAV_BATTERY_TYPE_LIPO,
                                         32767, volts, int(min(b.current_a * 100, 32767)), int(b.used_mah),
                                         -1, int(round(b.remaining * 100)))

    def _msg_local_position_ned(self, mav):
        s = self.plant.state
        r, v = s.quad_position, s.quad_velocity
        return mav.local_position_ned_encode(self._boot_ms(), float(r[0]), float(r[1]), float(r[2]),
                                             float(v[0]), float(v[1]), float(v[2]))

    def _msg_global_position_int(self, mav):
        s = self.plant.state
        r, v = s.quad_position, s.quad_velocity
        lat, lon, alt = self._global(*r)
        yaw = quat_to_euler(s.quad_quaternion)[2]
        hdg = int(round(math.degrees(yaw) % 360.0 * 100)) % 36000
        return mav.global_position_int_encode(self._boot_ms(), lat, lon, alt, int(round(-r[2] * 1000)),
                                              int(round(v[0] * 100)), int(round(v[1] * 100)),
                                              int(round(v[2] * 100)), hdg)

    def _msg_gps_raw_int(self, mav):
        s = self.plant.state
        lat, lon, alt = self._global(*s.quad_position)
        vel = int(round(float(np.hypot(*s.quad_velocity[:2])) * 100))
        return mav.gps_raw_int_encode(self._boot_us(), mavlink2.GPS_FIX_TYPE_3D_FIX, lat, lon, alt,
                                      80, 120, vel, 65535, 12)

    def _msg_attitude(self, mav):
        s = self.plant.state
        roll, pitch, yaw = quat_to_euler(s.quad_quaternion)
        w = s.quad_body_rate
        return mav.attitude_encode(self._boot_ms(), float(roll), float(pitch), float(yaw),
                                   float(w[0]), float(w[1]), float(w[2]))

    def _msg_attitude_quaternion(self, mav):
        s = self.plant.state
        q, w = s.quad_quaternion, s.quad_body_rate
        return mav.attitude_quaternion_encode(self._boot_ms(), float(q[0]), float(q[1]), float(q[2]),
                                              float(q[3]), float(w[0]), float(w[1]), float(w[2]))

    def _msg_odometry(self, mav):
        s = self.plant.state
        r, q, w = s.quad_position, s.quad_quaternion, s.quad_body_rate
        v_body = quat_to_rotation(q).T @ np.asarray(s.quad_velocity)   # child frame: body FRD
        cov = [math.nan] + [0.0] * 20       # MAVLink: NaN in the first element = covariance unknown
        return mav.odometry_encode(self._boot_us(), mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
                                   float(r[0]), float(r[1]), float(r[2]), [float(c) for c in q],
                                   float(v_body[0]), float(v_body[1]), float(v_body[2]),
                                   float(w[0]), float(w[1]), float(w[2]), cov, cov, 0,
                                   mavlink2.MAV_ESTIMATOR_TYPE_UNKNOWN, 100)

    def _msg_highres_imu(self, mav):
        s = self.plant.state
        R = quat_to_rotation(s.quad_quaternion)
        g = self.vehicle.gravity_m_s2
        f = R.T @ (self._accel - g * _E3)           # specific force, body FRD [m/s^2]
        w = s.quad_body_rate
        mag = R.T @ _MAG_NED_GAUSS
        h = self.config.home[2] - float(s.quad_position[2])
        p_hpa = 1013.25 * (1.0 - 2.25577e-5 * h) ** 5.25588
        return mav.highres_imu_encode(self._boot_us(), float(f[0]), float(f[1]), float(f[2]),
                                      float(w[0]), float(w[1]), float(w[2]), float(mag[0]), float(mag[1]),
                                      float(mag[2]), float(p_hpa), 0.0, float(h), 20.0, 0x1FFF)

    def _msg_servo_output_raw(self, mav):
        if self.autopilot.armed:
            pwm = np.clip(output_mapping.rpm_to_pwm_us(self._rpm_cmd, self.vehicle),
                          self.vehicle.pwm_min_us, self.vehicle.pwm_max_us)
            pwm = [int(round(x)) for x in pwm]
        else:
            pwm = [int(self.vehicle.pwm_min_us)] * 4
        return mav.servo_output_raw_encode(self._boot_us() & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)

    def _msg_vfr_hud(self, mav):
        s = self.plant.state
        v = s.quad_velocity
        yaw = quat_to_euler(s.quad_quaternion)[2]
        thr = output_mapping.thrust_N_to_normalized(
            float(np.sum(self.vehicle.k_t_N_per_rpm2 * self._rpm_cmd ** 2)), self.vehicle)
        return mav.vfr_hud_encode(float(np.hypot(v[0], v[1])), float(np.hypot(v[0], v[1])),
                                  int(math.degrees(yaw) % 360), int(round(thr * 100)),
                                  float(self.config.home[2] - s.quad_position[2]), float(-v[2]))

    def _msg_debug_vect(self, mav):
        s = self.plant.state
        tu = self._boot_us()
        rp, vp = s.payload_position, s.payload_velocity
        return [mav.debug_vect_encode(PAYLOAD_POSITION_NAME.encode(), tu, float(rp[0]), float(rp[1]), float(rp[2])),
                mav.debug_vect_encode(PAYLOAD_VELOCITY_NAME.encode(), tu, float(vp[0]), float(vp[1]), float(vp[2]))]

    def _msg_autopilot_version(self, mav):
        return mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                            0, 0, 0x534C474C4F414400 + self.config.system_id)

    # ------------------------------------------------------------------ status
    def status_line(self) -> str:
        """One line for humans: time, mode, armed, position, swing angle, link counters."""
        s = self.plant.state
        r = s.quad_position
        rx = sum(lk.stats.rx_messages for lk in self.links)
        drop = sum(lk.stats.dropped_unsigned + lk.stats.bad_crc + lk.stats.parse_errors for lk in self.links)
        return (f"t={self.time_s:8.2f} s  {self.autopilot.mode:8s} {'armed' if self.autopilot.armed else 'disarmed'}"
                f"  pos=({r[0]:+.2f}, {r[1]:+.2f}, {r[2]:+.2f}) m  swing={self.plant.swing_angle_deg():5.1f} deg"
                f"  rx={rx} rejected={self.counters['setpoints_rejected']} dropped={drop}")

    def state_is_finite(self) -> bool:
        """True when every plant state value is finite (checked by the robustness tests)."""
        return bool(np.all(np.isfinite(self.plant.state_vector)))


def _finite3(value, name: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers, got {value!r}") from None
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise ValueError(f"{name} must be 3 finite numbers [m/s], got {value!r}")
    return v


def _event(severity: int, text: str):
    from sim_bridge.autopilot import Event
    return Event(severity, text)


def _msg_name(msg_id: float) -> str | None:
    if not math.isfinite(msg_id):
        return None
    cls = mavlink2.mavlink_map.get(int(msg_id))
    return cls.msgname if cls is not None else None
