"""The simulated slung-load vehicle as a PX4-like MAVLink system (``slungload serve``, ``hitl``).

:class:`SimVehicle` couples the plant (``sim_bridge.plant.dynamics``), the emulated
autopilot (``sim_bridge.vehicle.autopilot``), the payload camera (``sim_bridge.camera.angles``)
and MAVLink links (``companion.mavlink.transport``). It identifies itself as
system 1 / component 1 (MAV_COMP_ID_AUTOPILOT1), a MAV_TYPE_QUADROTOR running
MAV_AUTOPILOT_PX4, and talks on one or more links at once (by default the two
PX4 SITL links: offboard API on udp 14540 sent from 14580, ground station on
udp 14550 sent from 18570).

Start of a flight (``VehicleConfig.start``): "ground" (default, like PX4
SITL) at home on the ground, disarmed, the payload resting on the ground
under the vehicle with the cable slack, LOCAL_POSITION origin at home; or
"air": airborne, armed, HOLD, at ``altitude_m`` above home (NED z =
-altitude) with the payload hanging at rest (Algorithm 3 hover settling),
like the thesis's flights that begin from a manually reached hover (sec. 5.1).
The plant has ground contact (the ground plane at home), so landing,
take-off and falling are physics.

Clock: ``speed`` times real time (default 1), or ``lockstep=True``, where the
vehicle only advances when :meth:`SimVehicle.advance` is awaited (tests).

Responsibilities are split: telemetry builders and per-link schedules in
``sim_bridge.vehicle.telemetry``, the MAV_CMD table in ``sim_bridge.vehicle.commands``, the
mission and parameter services in ``sim_bridge.vehicle.services`` (the mission protocol
itself in ``sim_bridge.vehicle.mission``), the battery in ``sim_bridge.vehicle.battery``; this
module runs the clock, the tick and
the table of incoming message types, and announces mode/arming changes (one place,
:meth:`SimVehicle._announce_changes`).

Evaluation channel (never for control): the true payload position and
velocity (NED, m and m/s) as DEBUG_VECT named :data:`PAYLOAD_POSITION_NAME`
and :data:`PAYLOAD_VELOCITY_NAME`, default 50 Hz (message id 250 for
SET_MESSAGE_INTERVAL); ``time_usec`` is vehicle time since boot.
"""
from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.geo import GeoReference
from companion.mavlink.transport import MavlinkLink, open_link
from companion.params import VehicleParams
from sim_bridge.vehicle.autopilot import (
    LOCKSTEP_REFUSAL, SEV_CRITICAL, EmulatedAutopilot, Event, SetpointRejected,
    decode_actuator_mixer_input, decode_actuator_target, decode_attitude_target, decode_position_target,
)
from sim_bridge.vehicle.battery import Battery, SitlBattery
from sim_bridge.vehicle.counters import VehicleCounters
from sim_bridge.vehicle.log_service import LogService, log_files_of
from sim_bridge.vehicle.commands import CommandHandler
from sim_bridge.vehicle.mission import MissionEvent, MissionProtocol
from sim_bridge.vehicle.params import ParamStore
from sim_bridge.vehicle.services import MissionService, ParamService, ftp_nak
from sim_bridge.vehicle.telemetry import (  # noqa: F401  (re-exported: the vehicle's public names)
    BUILDERS, CAPABILITIES, DEFAULT_RATES_HZ, FLIGHT_SW_VERSION, PAYLOAD_POSITION_NAME, PAYLOAD_VELOCITY_NAME,
    LinkSchedule, boot_us, msg_name, statustext_chunks,
)

#: PX4 SITL's links: offboard API (MAVSDK/MAVROS) and ground station.
DEFAULT_OFFBOARD_URL = "udpout://127.0.0.1:14540?local_port=14580"
DEFAULT_GCS_URL = "udpout://127.0.0.1:14550?local_port=18570"

#: PX4 SITL's default home (Zurich), used to publish global positions.
DEFAULT_HOME = (47.397742, 8.545594, 488.0)

#: PX4 SITL's boot until "Ready for takeoff!" on px4-sim [s] (``serve --ready-delay-s``'s default)
PX4_READY_DELAY_S = 10.0
#: when each readiness sign appears, as a fraction of the ready delay (PX4 v1.17 SITL measured, PX4 time
#: from its start: GPS 3D fix 4.1 s, first HOME_POSITION 4.8 s, system_status STANDBY 7.8 s, SYS_STATUS
#: pre-arm bit and arming 9.4 s; companion/mavlink/autopilot.py)
BOOT_STAGES = {"gps": 0.44, "home": 0.51, "standby": 0.83, "prearm": 1.0}

#: Largest initial quadrotor velocity or swing (payload relative velocity) a start may ask [m/s]
MAX_START_SPEED_M_S = 20.0

#: Hover time before boot that settles the autopilot's integrators [s].
PREBOOT_HOVER_S = 6.0

#: ticks a free-running vehicle may run back to back to catch up with the wall clock before it sleeps
#: (beyond 0.25 s of backlog it drops the backlog and counts an overrun: never a spiral)
MAX_CATCHUP_TICKS = 20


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
    log_dir : path or None
        ``*.ulg`` / ``*.tlog`` files listed for log download with the tlog (:mod:`sim_bridge.vehicle.log_service`).
    rates_hz : mapping or None
        Overrides of :data:`DEFAULT_RATES_HZ`.
    start : {"ground", "air"}
        "ground" (default, like PX4 SITL): at home on the ground, disarmed,
        the payload resting on the ground under the vehicle, cable slack.
        "air": airborne, armed, HOLD at ``altitude_m`` with the payload hanging at rest.
    autopilot : {"px4", "thesis"}
        The emulated autopilot's cascade: PX4's (default) or the thesis's Table 3.2 cascade.
    ready_delay_s : float
        Boot time before the vehicle can arm (``start="ground"`` only), as PX4 SITL's estimator and
        checks take about 10 s (``serve``'s default, :data:`PX4_READY_DELAY_S`): until then arming is
        TEMPORARILY_REJECTED and the readiness signs come in PX4's order (:data:`BOOT_STAGES`). 0 (the
        in-process default, for ``hitl`` and tests): ready at once.
    actuator_input : {"motors", "mixer", "refuse"}
        How SET_ACTUATOR_CONTROL_TARGET group 0 is read (a PX4 v1.13 personality): "motors" (default,
        controls[i] = motor i, as through a passthrough mixer), "mixer" (PX4 v1.13's mixer input, mixed
        by ``px4_mixer``, "quad_w" as v1.13's SITL iris or "quad_x"), "refuse" (a lockstep build: dropped
        with PX4's text).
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
    log_dir: str | None = None
    rates_hz: Mapping[str, float] | None = None
    start: str = "ground"
    autopilot: str = "px4"
    ready_delay_s: float = 0.0
    actuator_input: str = "motors"
    px4_mixer: str = "quad_w"

    def __post_init__(self):
        if self.start not in ("ground", "air"):
            raise ValueError(f"VehicleConfig.start must be 'ground' or 'air', got {self.start!r}")
        if self.autopilot not in ("px4", "thesis"):
            raise ValueError(f"VehicleConfig.autopilot must be 'px4' or 'thesis', got {self.autopilot!r}")
        if isinstance(self.links, str):
            object.__setattr__(self, "links", (self.links,))
        if self.actuator_input not in ("motors", "mixer", "refuse"):
            raise ValueError(f"VehicleConfig.actuator_input must be motors, mixer or refuse, got {self.actuator_input!r}")
        if not (isinstance(self.ready_delay_s, (int, float)) and 0 <= self.ready_delay_s <= 600):
            raise ValueError(f"VehicleConfig.ready_delay_s must be in [0, 600] s, got {self.ready_delay_s!r}")
        for name in ("altitude_m", "speed", "rate_hz"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"VehicleConfig.{name} must be a positive number, got {v!r}")
        if self.altitude_m > 1000:
            raise ValueError("VehicleConfig.altitude_m must be <= 1000 m")
        for name in ("payload_relative_velocity_m_s", "quad_velocity_m_s"):
            object.__setattr__(self, name, _finite3(getattr(self, name), f"VehicleConfig.{name}"))
            speed = math.sqrt(sum(x * x for x in getattr(self, name)))
            if speed > MAX_START_SPEED_M_S:      # -1000 m/s was once accepted and failed later
                raise ValueError(f"VehicleConfig.{name}: {speed:g} m/s exceeds {MAX_START_SPEED_M_S:g} m/s")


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
    plant : sim_bridge.plant.dynamics.Plant
    autopilot : EmulatedAutopilot
    params : ParamStore
    links : list of MavlinkLink (after start)
    counters : dict         command / setpoint / error counters (see docs/sim_bridge.md)
    scenario_start_t_s : float or None
        Vehicle time at which an armed scenario start was applied (the time
        stamp of the first telemetry showing it); None before.
    """

    def __init__(self, vehicle: VehicleParams | str | Path | None = None, config: VehicleConfig | None = None):
        from sim_bridge.plant.dynamics import Plant
        from companion.control.gains import ControllerGains

        if not isinstance(vehicle, VehicleParams):
            vehicle = VehicleParams.from_toml(vehicle)
        self.vehicle = vehicle
        self.config = config if config is not None else VehicleConfig()
        cfg = self.config
        self.params = ParamStore({"SLG_CAM_RATE": cfg.camera_rate_hz, "SLG_CAM_NOISE": cfg.camera_noise_std_tan,
                                  "SLG_CAM_DROP": cfg.camera_dropout_probability, **dict(cfg.params)})
        from sim_bridge.plant.config import PlantConfig
        pcfg = cfg.plant_config if cfg.plant_config is not None else PlantConfig()
        if pcfg.ground_z_m is None:     # the ground at home: the quadrotor's CoM is at z = 0 standing on it
            pcfg = pcfg.replace(ground_z_m=pcfg.gear_height_m)
        self.plant = Plant(vehicle, pcfg)
        gains = ControllerGains.from_toml(cfg.gains_path)
        self.autopilot = EmulatedAutopilot(vehicle, self.params, gains, rate_hz=cfg.rate_hz, cascade=cfg.autopilot,
                                           home=GeoReference(*cfg.home), ground_z_m=pcfg.ground_z_m,
                                           gear_height_m=pcfg.gear_height_m, gear_half_width_m=pcfg.gear_half_width_m)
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
        self._link_states: list[LinkSchedule] = []
        self._tasks: list[asyncio.Task] = []
        self._running = False
        self._stopped: asyncio.Event | None = None
        self.counters = VehicleCounters()
        self.last_reject_reason = ""   # why the last setpoint was rejected
        self.last_error = ""           # the last internal error (handler, autopilot, telemetry)
        self.log_service = LogService(log_files_of(cfg.tlog_path, cfg.log_dir), flush=self._flush_tlogs)
        self.physical_battery = Battery()
        self.sitl_battery = SitlBattery()
        self.accel_m_s2 = np.zeros(3)      # quadrotor acceleration of the last tick (HIGHRES_IMU) [m/s^2]
        self.rpm_cmd = np.asarray(self.plant.hover_rpm(), dtype=float)   # last motor commands [RPM]
        self._camera = None
        self._camera_key = None
        self._listeners: list[Callable[[Any, MavlinkLink], None]] = []
        self._tick_hooks: list[Callable[["SimVehicle"], None]] = []
        self.statustexts: list[tuple[float, int, str]] = []
        self.mode_history: list[tuple[float, str]] = []
        self._scenario_start: dict | None = None
        self.scenario_start_t_s: float | None = None
        self._announced = (self.autopilot.mode, self.autopilot.armed)   # last announced (mode, armed)
        self.geo = GeoReference(*cfg.home)    # home: origin of LOCAL_POSITION_NED, PX4's map projection
        self.commands = CommandHandler(self)
        self.missions = MissionProtocol(cfg.system_id, cfg.component_id)
        self.mission_service = MissionService(self)
        self.param_service = ParamService(self)
        self.last_landing_target = None                 # last LANDING_TARGET sent (REQUEST_MESSAGE resends it)
        self._mix = None                                # PX4 v1.13 mixer of actuator_input "mixer"
        self._last_refusal_s = -math.inf
        self._messages = self._message_table()
        self.reset()

    # --------------------------------------------------------------- lifecycle
    def reset(self) -> None:
        """Start state: on the ground, disarmed (``start="ground"``), or airborne, armed, HOLD at ``altitude_m``."""
        cfg = self.config
        if cfg.start == "ground":
            self.plant.reset_on_ground()
            self.autopilot.reset(0.0, self.plant.state, armed=False, landed=True)
            self.time_s = 0.0
            self.mode_history.append((self.time_s, self.autopilot.mode))
            self._announced = (self.autopilot.mode, self.autopilot.armed)
            self._v_prev = np.array(self.plant.state.quad_velocity)
            return
        start = (0.0, 0.0, -float(cfg.altitude_m))
        # warm up the autopilot's integrators (its model mass is 0.9 of the truth, sec. 3.4.3)
        # by hovering before boot, so that the vehicle really holds its altitude from t = 0
        self.plant.reset(quad_position=start)
        self.autopilot.reset(0.0, self.plant.state, armed=True)
        n = int(round(PREBOOT_HOVER_S * cfg.rate_hz))
        for k in range(n):
            rpm, _ = self.autopilot.update(k * self.dt, self.plant.state)
            self.plant.step(self.dt, rpm)
        if cfg.initial_state_on_offboard:
            self.plant.reset(quad_position=start)
            self.arm_scenario_start(cfg.quad_velocity_m_s, cfg.payload_relative_velocity_m_s,
                                    at_camera_frame=cfg.scenario_start_at_camera_frame)
        else:
            self.plant.reset(quad_position=start, quad_velocity=cfg.quad_velocity_m_s,
                             payload_relative_velocity=cfg.payload_relative_velocity_m_s)
        self.autopilot.warm_start(0.0, self.plant.state)   # HOLD here, keeping the settled integrators
        self.time_s = 0.0
        self.mode_history.append((self.time_s, self.autopilot.mode))
        self._announced = (self.autopilot.mode, self.autopilot.armed)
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
        tlog_clock = None
        if cfg.lockstep:      # tlog stamps in vehicle time (wall time for real-time runs)
            wall0 = time.time() - self.time_s
            tlog_clock = lambda: wall0 + self.time_s  # noqa: E731
        try:
            for i, url in enumerate(cfg.links):
                link = await open_link(url, source_system=cfg.system_id, source_component=cfg.component_id,
                                       signing_key=cfg.signing_key, queue_size=0,
                                       tlog_path=cfg.tlog_path if i == 0 else None, tlog_clock=tlog_clock)
                link.add_listener(lambda msg, link=link: self._on_message(msg, link))
                self.links.append(link)
                self._link_states.append(LinkSchedule(link, self._rates))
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

    def _flush_tlogs(self) -> None:
        for link in self.links:
            link.flush_tlog()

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
            self.step()
        await asyncio.sleep(0)

    async def run_until(self, predicate: Callable[["SimVehicle"], bool], timeout_s: float) -> bool:
        """Lockstep: advance tick by tick until ``predicate(self)`` or ``timeout_s`` of vehicle time."""
        if not self.config.lockstep:
            raise RuntimeError("run_until() is for lockstep mode")
        end = self.time_s + float(timeout_s)
        while self.time_s < end - 1e-12:
            await asyncio.sleep(0)
            self.step()
            if predicate(self):
                return True
        return bool(predicate(self))

    async def _realtime_loop(self) -> None:
        loop = asyncio.get_running_loop()
        speed = float(self.config.speed)
        wall0, sim0 = loop.time(), self.time_s
        max_catchup = MAX_CATCHUP_TICKS
        while self._running:
            target = sim0 + speed * (loop.time() - wall0)
            n = 0
            while self.time_s + 0.5 * self.dt <= target and n < max_catchup:
                self.step()
                n += 1
            if target - self.time_s > 0.25 * speed + 5 * self.dt:
                # cannot keep up: drop the backlog instead of spiralling
                self.counters.overruns += 1
                wall0, sim0 = loop.time(), self.time_s
            next_wall = wall0 + (self.time_s + self.dt - sim0) / speed
            await asyncio.sleep(max(0.0, next_wall - loop.time()))

    # -------------------------------------------------------------------- tick
    def step(self) -> None:
        """One tick (``dt``): the emulated PX4's update, the plant's physics step, telemetry due. The
        run loop calls it; a script that drives the vehicle without links (lockstep) calls it directly."""
        ap = self.autopilot
        t = self.time_s
        state = self.plant.state
        mode_before = ap.mode
        try:
            rpm, events = ap.update(t, state)
        except Exception as exc:  # a controller bug must not stop the vehicle: hold the last command
            self.counters.tick_errors += 1
            self.last_error = f"autopilot error: {exc!r}"
            rpm, events = self.rpm_cmd, []
        st = self._scenario_start
        if st is not None and not st["due"] and mode_before == "OFFBOARD":
            st["due"] = True              # OFFBOARD was accepted since the last tick
        restarted = False
        v_stepped = None
        self.plant.motors_stopped = not ap.armed      # disarmed: rotors off, physics goes on (it falls)
        try:
            self.plant.step(self.dt, rpm)
            v_stepped = np.array(self.plant.state.quad_velocity)
            restarted = self._apply_scenario_start(round(t + self.dt, 9))
        except (RuntimeError, ValueError) as exc:
            self.counters.plant_errors += 1
            ap.landed, ap.armed = True, False
            events.append(Event(SEV_CRITICAL, f"Simulation stopped: {exc}"[:200]))
        self.rpm_cmd = np.asarray(rpm, dtype=float)
        pack = self.battery                       # only the pack that is reported is drained
        if pack is self.sitl_battery:
            pack.update(self.dt, ap.armed, ap.params)
        else:
            pack.update(self.dt, self.rpm_cmd if ap.armed else np.zeros(4), self.vehicle)
        ap.battery_remaining = pack.remaining
        self.time_s = round(t + self.dt, 9)
        self.tick_count += 1
        new_state = self.plant.state
        v = np.asarray(new_state.quad_velocity)
        # a scenario start is a re-initialisation, not an acceleration: the IMU sees the step
        self.accel_m_s2 = ((v_stepped if restarted else v) - self._v_prev) / self.dt
        self._v_prev = v.copy()
        for ev in events:
            if isinstance(ev, MissionEvent):
                self.mission_service.event(ev)
            else:
                self.statustext(ev.severity, ev.text)
        self.mission_service.poll()
        self.param_service.poll()
        self._announce_changes()
        if self._running:
            self._send_telemetry()
            self._send_camera()
            self.log_service.tick()
            for hook in self._tick_hooks:
                hook(self)

    @property
    def battery(self):
        """The pack the vehicle reports and PX4's battery failsafe reads: PX4 SITL's simulated one
        (SIM_BAT_ENABLE 1, PX4's default) or the physical one (0); :mod:`sim_bridge.vehicle.battery`."""
        return self.sitl_battery if int(self.autopilot.params["SIM_BAT_ENABLE"]) else self.physical_battery

    # --------------------------------------------------------------- receiving
    def _targets_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, self.config.system_id) or tc not in (0, self.config.component_id):
            self.counters.ignored_other_target += 1
            return False
        return True

    def _on_message(self, msg, link: MavlinkLink) -> None:
        try:
            self._handle(msg, link)
        except Exception as exc:  # a bug must not kill the link; count and report it
            self.counters.handler_errors += 1
            self.last_error = f"handler {msg.get_type()}: {exc!r}"
        self._announce_changes()
        for cb in self._listeners:
            try:
                cb(msg, link)
            except Exception as exc:  # a listener's bug must not kill the link; count it
                self.counters.listener_errors += 1
                self.last_error = f"listener: {exc!r}"

    def _message_table(self) -> dict[str, tuple[bool, Callable[[Any, MavlinkLink], None]]]:
        """Incoming message type -> (must target us, handler)."""
        return {
            "SET_POSITION_TARGET_LOCAL_NED": (True, lambda m, lk: self._setpoint(lambda: decode_position_target(
                m, self.autopilot.yaw_rad(self.plant.state), self.plant.state.quad_position))),
            "SET_ATTITUDE_TARGET": (True, lambda m, lk: self._setpoint(lambda: decode_attitude_target(m))),
            "SET_ACTUATOR_CONTROL_TARGET": (True, self._actuator_target),
            "COMMAND_LONG": (True, self.commands.handle),
            "COMMAND_INT": (True, self.commands.handle),
            "PARAM_REQUEST_LIST": (True, self.param_service.request_list),
            "PARAM_REQUEST_READ": (True, self.param_service.request_read),
            "PARAM_SET": (True, self.param_service.set),
            "HEARTBEAT": (False, self._heartbeat),
            "MANUAL_CONTROL": (False, self._manual_control),
            "TIMESYNC": (False, self._timesync),
            "PING": (False, self._ping),
            **{name: (False, self.mission_service.handle) for name in (   # MissionProtocol checks the target itself
                "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
                "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL")},
            "MISSION_SET_CURRENT": (True, self.mission_service.set_current_msg),
            "FILE_TRANSFER_PROTOCOL": (False, self._ftp),
            "LOG_REQUEST_LIST": (True, self.log_service.request_list),
            "LOG_REQUEST_DATA": (True, self.log_service.request_data),
            "LOG_REQUEST_END": (True, self.log_service.request_end),
        }

    def _handle(self, msg, link: MavlinkLink) -> None:
        entry = self._messages.get(msg.get_type())
        if entry is None:
            return
        must_target, handler = entry
        if must_target and not self._targets_us(msg):
            return
        handler(msg, link)

    def _heartbeat(self, msg, link: MavlinkLink) -> None:
        """A ground station's HEARTBEAT (MAV_TYPE_GCS) keeps its link alive for NAV_DLL_ACT, as PX4 counts it."""
        if msg.type == mavlink2.MAV_TYPE_GCS:
            self.autopilot.gcs_heartbeat(self.time_s)

    def _manual_control(self, msg, link: MavlinkLink) -> None:
        """MANUAL_CONTROL (a joystick: QGroundControl, MAVSDK's manual_control): the sticks of POSCTL."""
        if msg.target not in (0, self.config.system_id):
            self.counters.ignored_other_target += 1
            return
        self.autopilot.manual_control(msg.x, msg.y, msg.z, msg.r, self.time_s)

    def _setpoint(self, decode: Callable[[], Any]) -> None:
        try:
            sp = decode()
        except SetpointRejected as exc:
            self.counters.setpoints_rejected += 1
            self.autopilot.reject_setpoint()
            self.last_reject_reason = str(exc)
            return
        self.autopilot.accept_setpoint(self.time_s, sp)

    def _actuator_target(self, msg, link: MavlinkLink) -> None:
        """SET_ACTUATOR_CONTROL_TARGET in the configured personality (``VehicleConfig.actuator_input``)."""
        mode = self.config.actuator_input
        if mode == "refuse":          # PX4 v1.13 with lockstep: the receiver returns early, once a second said
            self.counters.setpoints_rejected += 1
            self.last_reject_reason = LOCKSTEP_REFUSAL
            if self.time_s - self._last_refusal_s >= 1.0:
                self._last_refusal_s = self.time_s
                self.statustext(mavlink2.MAV_SEVERITY_ERROR, LOCKSTEP_REFUSAL)
            return
        if mode == "mixer":
            if self._mix is None:
                from companion.mavlink.output_mapping import px4_mix
                self._mix = px4_mix(self.config.px4_mixer)
            self._setpoint(lambda: decode_actuator_mixer_input(msg, self.vehicle, self._mix))
            return
        self._setpoint(lambda: decode_actuator_target(msg, self.vehicle))

    def _timesync(self, msg, link: MavlinkLink) -> None:
        if msg.tc1 == 0:
            link.send(link.mav.timesync_encode(int(round(self.time_s * 1e9)), msg.ts1))

    def _ping(self, msg, link: MavlinkLink) -> None:
        if msg.target_system == 0 and msg.target_component == 0:   # a request: answer it
            link.send(link.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def _ftp(self, msg, link: MavlinkLink) -> None:
        """MAVFTP is not offered: every request gets a NAK (UnknownCommand), so clients fall back at once."""
        if msg.target_system in (0, self.config.system_id) and msg.target_component in (0, self.config.component_id):
            self.counters.ftp_naks += 1
            link.send(link.mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                             ftp_nak(msg.payload)))

    # --------------------------------------------------------------- telemetry
    def _link_state(self, link: MavlinkLink) -> LinkSchedule:
        for ls in self._link_states:
            if ls.link is link:
                return ls
        raise KeyError("unknown link")

    def running_links(self) -> list[MavlinkLink]:
        """The links to send on (none before start / after stop)."""
        return [ls.link for ls in self._link_states] if self._running else []

    def can_send(self, name: str | None) -> bool:
        """True for every message the vehicle can send on request or as a stream."""
        return name in BUILDERS or name == "LANDING_TARGET"

    def set_message_interval(self, link: MavlinkLink, msg_id: float, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL on ``link`` (:meth:`telemetry.LinkSchedule.set_interval`); MAV_RESULT."""
        return self._link_state(link).set_interval(msg_name(msg_id), interval_us, self.time_s, self.dt)

    def message_interval(self, link: MavlinkLink, name: str | None) -> float | None | bool:
        """MAV_CMD_GET_MESSAGE_INTERVAL on ``link`` (:meth:`telemetry.LinkSchedule.interval`)."""
        return self._link_state(link).interval(name, 1.0 / float(self.params["SLG_CAM_RATE"]))

    def statustext(self, severity: int, text: str, link: MavlinkLink | None = None) -> None:
        """Send STATUSTEXT to ``link`` or all links; also kept in ``statustexts``.

        Longer than 50 characters: MAVLink 2 chunks with one non-zero ``id`` and ``chunk_seq`` 0, 1, ...
        (``telemetry.statustext_chunks``: a text of exactly 50 k characters ends with an empty chunk).
        """
        self.statustexts.append((self.time_s, severity, text))
        if not self._running:
            return
        chunks = statustext_chunks(text)
        sid = (len(self.statustexts) % 65535) + 1 if len(chunks) > 1 else 0
        targets = [link] if link is not None else [ls.link for ls in self._link_states]
        for lk in targets:
            for k, ch in enumerate(chunks):
                lk.send(lk.mav.statustext_encode(severity, ch, sid, k))

    def _announce_changes(self) -> None:
        """The one place that records mode changes and announces mode/arming changes with a HEARTBEAT at once."""
        ap = self.autopilot
        if ap.mode != self._announced[0]:
            self.mode_history.append((self.time_s, ap.mode))
        changed = (ap.mode, ap.armed) != self._announced
        self._announced = (ap.mode, ap.armed)
        if changed and self._running:   # at once, not at the next 1 Hz heartbeat
            for ls in self._link_states:
                self.send_message(ls.link, "HEARTBEAT")

    def _send_telemetry(self, force_heartbeat: bool = False) -> None:
        for ls in self._link_states:
            for name in ls.due(self.time_s, force_heartbeat):
                self.send_message(ls.link, name)

    def send_message(self, link: MavlinkLink, name: str) -> None:
        """Build and send one telemetry message (``telemetry.BUILDERS``) on ``link``; errors are counted."""
        if name == "LANDING_TARGET":
            if self.last_landing_target is not None:
                link.send(self.last_landing_target)
            return
        build = BUILDERS.get(name)
        if build is None:
            return
        try:
            msgs = build(self, link.mav)
        except Exception as exc:
            self.counters.telemetry_errors += 1
            self.last_error = f"telemetry {name}: {exc!r}"
            return
        for m in (msgs if isinstance(msgs, list) else [msgs]):
            link.send(m, allow_nonfinite=(name == "ODOMETRY"))

    def _send_camera(self) -> None:
        key = (self.params["SLG_CAM_RATE"], self.params["SLG_CAM_NOISE"], self.params["SLG_CAM_DROP"])
        if self._camera is None or key != self._camera_key:
            from sim_bridge.camera.angles import CameraModel
            self._camera = CameraModel(self.vehicle, rate_hz=key[0], noise_std_tan=key[1],
                                       dropout_probability=key[2], seed=self.config.camera_seed)
            self._camera_key = key
        if self.autopilot.landed:
            return
        obs = self._camera.observe(self.time_s, self.plant.state)
        if obs is None:
            return
        tx, ty = obs
        m = None
        for ls in self._link_states:
            m = ls.link.mav.landing_target_encode(boot_us(self), 0, mavlink2.MAV_FRAME_BODY_FRD,
                                                  math.atan(tx), math.atan(ty), 0.0, 0.0, 0.0)
            if ls.landing_target_due(self.time_s):
                ls.link.send(m)
        self.last_landing_target = m

    # ------------------------------------------------------------------ status
    def booted(self, stage: str = "prearm") -> bool:
        """True once the boot stage (:data:`BOOT_STAGES`) is reached; "prearm": ready to arm."""
        cfg = self.config
        if cfg.start != "ground" or cfg.ready_delay_s <= 0:
            return True
        return self.time_s + 1e-9 >= BOOT_STAGES[stage] * cfg.ready_delay_s

    def status_line(self) -> str:
        """One line for humans: time, mode, armed, position, swing angle, link counters."""
        s = self.plant.state
        r = s.quad_position
        rx = sum(lk.stats.rx_messages for lk in self.links)
        drop = sum(lk.stats.dropped_unsigned + lk.stats.bad_crc + lk.stats.parse_errors for lk in self.links)
        return (f"t={self.time_s:8.2f} s  {self.autopilot.mode:8s} {'armed' if self.autopilot.armed else 'disarmed'}"
                f"  pos=({r[0]:+.2f}, {r[1]:+.2f}, {r[2]:+.2f}) m  swing={self.plant.swing_angle_deg():5.1f} deg"
                f"  rx={rx} rejected={self.counters.setpoints_rejected} dropped={drop}")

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


