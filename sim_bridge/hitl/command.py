"""``slungload hitl``: the companion flying the simulated vehicle over real MAVLink bytes, end to end.

The vehicle (``sim_bridge.vehicle.vehicle.SimVehicle``: plant, emulated PX4, camera)
runs in this process; the companion (``companion.mavlink.flight``) talks to it
over UDP sockets on the loopback interface, exactly as it would talk to PX4:
heartbeat, SET_MESSAGE_INTERVAL, pre-streamed setpoints, OFFBOARD, the
schedule, HOLD. Nothing is shared in memory between the two sides except the
event loop.

Scenarios (built-in ``sim1``..``sim6`` or a scenario TOML) start from their
initial state: the vehicle hovers at rest in HOLD until the companion's
OFFBOARD request is accepted; then, at the next camera frame instant, the
plant is re-initialised to the scenario's quadrotor velocity and payload swing
disturbance (``VehicleConfig(initial_state_on_offboard=True)``, i.e.
``SimVehicle.arm_scenario_start``: thesis Algorithm 3, the payload at its
hover offset, the disturbance as a relative velocity), and the schedule's
``t = 0`` is the first control tick with telemetry of that state. A scenario
without maneuvers (Sims 1 and 4) holds the start position. A plain schedule
TOML is flown from the hover.

The end: a scenario is flown for its ``duration_s`` (the thesis's window; its metrics, the keys of
``slungload sim``, are computed over it). If the vehicle still moves then (Sims 2, 3, 5, 6 fly on at
their end velocity, eq. (2.30)), the companion flies its shaped stop (``companion.mavlink.flight_stop``)
and holds at rest before handing back to HOLD; the stop is reported apart (``stop_*``), the hand-back
state at rest (``handback_*``). A vehicle handed back faster than ``HANDBACK_AT_REST_SPEED_M_S``
(a stop refused by the gates, or none flown) is exit 1, not 0 (docs/reliability.md). Controllers: A, B, C (ch. 3) and the MPCs D, E
(ch. 4); the MPC gets the scheduler's trajectory over its horizon, as in
``slungload sim``.

Clock: ``--speed max`` (default) runs the vehicle in lockstep, one 10 ms tick
after each command it receives (the companion ticks on the vehicle's clock);
``--speed X`` runs it free at X times real time.

``--autopilot px4-sitl[=LAUNCHER]`` flies a real PX4 SITL instead of the in-process vehicle:
``slungload px4-sim`` (the plant, lockstep at ``--speed``), PX4 SITL on a free instance and
``slungload fly ... --arm --land --clock vehicle`` run together and report like ``hitl``
(sim_bridge/hitl/px4.py; docs/px4_sim.md).
"""
from __future__ import annotations

import argparse
import asyncio
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from companion.mavlink.flight_config import flight_default, stop_default

HELP = "fly a scenario (default sim2, Controller C) end to end against the simulated vehicle over MAVLink/UDP"
DESCRIPTION = __doc__

#: MPC_XY_VEL_MAX of the simulated vehicle in hitl: PX4's own default (sim_bridge's is 1 m/s);
#: the thesis's Sims 2-3 fly at 6 m/s, which --output setpoint must be allowed to track.
HITL_XY_VEL_MAX_M_S = 12.0

#: Controllers the companion can fly (companion.control.factory.make_controller).
CONTROLLERS = ("A", "B", "C", "D", "E")

#: The companion's link watchdog in lockstep [s of wall-clock silence]. In lockstep the in-process
#: vehicle's clock stops whenever this host stalls, so wall-clock silence measures the host's
#: scheduling, not a lost vehicle: on a loaded machine the 0.5 s of a real flight ended hour-long
#: soaks after 2.5 and 36 vehicle-minutes (exit 3, measured). A hung vehicle is still caught.
LOCKSTEP_LINK_TIMEOUT_S = 5.0

SETPOINT_TYPES = ("SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """hitl's options; the flight's take FlightConfig's defaults, hitl's own :class:`HitlOptions`'."""
    p.add_argument("target", nargs="?", default="sim2",
                   help="scenario name (sim1 ... sim6), scenario TOML or schedule TOML (default: sim2)")
    p.add_argument("--controller", choices=CONTROLLERS, default=flight_default("controller"),
                   help="A, B, C (geometric, ch. 3) or D, E (MPC, ch. 4) (default: %(default)s)")
    p.add_argument("--output", choices=("setpoint", "attitude", "actuator"), default=HitlOptions.output,
                   help="companion output level (default: %(default)s)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: runs/hitl-TARGET-CONTROLLER-OUTPUT, "
                   "numbered -2, -3, ... instead of overwriting an earlier run)")
    p.add_argument("--speed", default="max", help="'max' (lockstep, default) or a factor of real time, e.g. 1, 2; free-running needs about 0.4 of a core per 1x (it warns when the companion fell behind)")
    p.add_argument("--rate-hz", type=float, default=None, help="control rate [Hz] (default: the scenario's, 100)")
    p.add_argument("--no-compare", action="store_true",
                   help="skip the in-process 'slungload sim ... --payload-source camera' run for comparison")
    p.add_argument("--force", action="store_true",
                   help="fly a schedule that fails the pre-flight check anyway (loudly; the envelope monitor stays on)")
    p.add_argument("--stop", choices=("shaped", "hold"), default=stop_default(),
                   help="how the flight stops when it must stop moving (a window or schedule ending moving, Ctrl-C, "
                        "a refused replan, on_breach = \"STOP\"): a shaped stop to rest, then HOLD, or HOLD at once "
                        "(default: %(default)s)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.add_argument("--video", action="store_true", help="also write scene.mp4 (third-person view) and, with "
                   "--payload-source image, camera.mp4 (the companion's camera view with the detection overlay)")
    p.add_argument("--payload-source", choices=("camera", "image"), default=HitlOptions.payload_source,
                   help="camera: LANDING_TARGET angles (thesis sec. 5.3); image: the rendered camera streamed as "
                        "MJPEG on loopback, the marker detected on the companion (docs/camera.md)")
    p.add_argument("--autopilot", default="sim", metavar="sim|px4-sitl[=LAUNCHER]",
                   help="sim: the in-process vehicle (default); px4-sitl: a real PX4 SITL flying px4-sim, the "
                        "launcher given, else $SLUNGLOAD_PX4_SITL, else ../shared/px4-sitl/px4-sitl (PX4 boots on "
                        "the ground: the companion arms, takes off, flies the schedule, lands)")
    from companion.vision.options import add_image_payload_arguments
    add_image_payload_arguments(p, "with --payload-source image")


def parse_speed(text: str) -> float | None:
    """None for 'max' (lockstep), else a positive factor."""
    if str(text).strip().lower() == "max":
        return None
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"--speed must be 'max' or a positive number, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise ValueError(f"--speed must be 'max' or a positive number, got {text!r}")
    return v


def load_target(target: str, hold_s: float = 2.0):
    """A ``sim_bridge.sim.scenario.Scenario`` for a scenario name/file or a schedule file.

    A TOML holding only schedule keys (name, description, shaper, maneuver) is a
    schedule: flown from hover, for the schedule's end plus ``hold_s``, with no noise.
    """
    from companion.params import VehicleParams
    from companion.schedule import SCHEDULE_KEYS, load_schedule, read_schedule_file
    from sim_bridge.sim.scenario import BUILTIN, Scenario
    if target in BUILTIN:
        return Scenario.load(target), False
    path = Path(target)
    if not path.exists():
        raise ValueError(f"{target}: no such scenario or file (built-in: {', '.join(BUILTIN)})")
    data = read_schedule_file(path)            # the one loader: binary, deeply nested files are one line
    if set(data) <= SCHEDULE_KEYS:
        vehicle = VehicleParams.from_toml(None)
        sched = load_schedule(path, period_s=vehicle.swing_period_s, g=vehicle.gravity_m_s2)
        d = dict(data)
        limits = d.pop("limits", None)             # a schedule's [limits]: kept with its schedule
        d.setdefault("name", path.stem)
        d["duration_s"] = sched.end_time_s + hold_s
        sc = Scenario.from_dict(d, source=str(path), base_dir=path.parent)
        if limits is not None:
            sc = sc.replace(schedule=sched)          # the file's schedule, [limits] included
        return sc, True
    return Scenario.from_toml(path), False


@dataclass(frozen=True)
class HitlOptions:
    """How :func:`run_hitl` flies (its keywords). The flight's own options default to FlightConfig's
    (``flight_default``); the rest are hitl's: the vehicle beside the flight, its camera stream, the logs.

    controller : {"A", "B", "C", "D", "E"}
    output : {"setpoint", "attitude", "actuator"}
        hitl's ``"actuator"`` is Controller C's motors (``FlightConfig.output = "motors"``: the emulated
        vehicle takes group 0 as motors, as ``fly --output motors``).
    out_dir : path, optional
        Where flight.tlog, history.csv, metrics.json and plots go (nothing written if None).
    speed : float or None
        None: lockstep (as fast as possible); else the vehicle runs at this multiple of real time.
    rate_hz : float, optional
        Control rate (default: the scenario's controller rate).
    payload_source : {"camera", "image"}
        ``"image"``: the vehicle renders its camera (``camera``, a ``CameraConfig``; default the
        shipped file) and serves it as MJPEG on loopback (``sim_bridge.camera.stream``); the companion
        opens it (``companion.vision.source``) and flies on the detected marker (``measurement``,
        ``estimator`` of ``companion.vision.pipeline.ImagePayloadSource``).
    start, autopilot, vehicle_params : str, str, dict
        The vehicle's boot (``"air"``: the thesis's hover; ``"ground"``: as plain ``serve``), its
        cascade (``"thesis"`` or ``"px4"``) and PARAM values (default: MPC_XY_VEL_MAX 12 m/s).
        ``start="ground", autopilot="px4", vehicle_params={}`` is plain ``slungload serve``.
    arm, land : bool
        ``fly --arm`` (on the ground: take off first) and ``fly --land``.
    shaped_stop : bool
        ``FlightConfig.shaped_stop``: a scenario whose window (``duration_s``) ends with the vehicle moving
        (Sims 2, 3, 5, 6 fly on at the end velocity, eq. (2.30)) is brought to rest by the companion's shaped
        stop before the hand-back (``companion.mavlink.flight_stop``); the thesis's metrics stay those of
        the window, the stop is reported apart (``stop_*``, ``handback_*``). False: handed back as it
        moves, which is not exit 0 (``companion.metrics.handback_problem``).
    """

    controller: str = flight_default("controller")
    output: str = "actuator"
    out_dir: str | Path | None = None
    speed: float | None = None
    rate_hz: float | None = None
    status: bool = flight_default("status")
    plots: bool = True
    is_schedule: bool = False
    status_stream: Any = None
    force: bool = flight_default("force")
    payload_source: str = "camera"
    camera: Any = None
    measurement: str = flight_default("camera_measurement")
    estimator: str = flight_default("camera_estimator")
    video: bool = False
    start: str = "air"
    autopilot: str = "thesis"
    arm: bool = flight_default("arm")
    land: bool = flight_default("land")
    vehicle_params: dict | None = None
    shaped_stop: bool = flight_default("shaped_stop")


async def run_hitl(scenario, options: HitlOptions | None = None, **overrides):
    """Fly ``scenario`` (a ``sim_bridge.sim.scenario.Scenario``) against an in-process SimVehicle over
    loopback UDP, with ``options`` (:class:`HitlOptions`) and ``overrides`` of its fields as keywords.

    The flight is ``companion.mavlink.flight_runner.run_flight``'s, as ``fly``'s; hitl adds its vehicle
    (:class:`HitlVehicle`: the emulated vehicle, its lockstep driver, its camera stream, its truth).

    Returns
    -------
    (FlightResult, dict)
        The flight and its metrics (the keys of ``slungload sim`` plus flight statistics).
    """
    from companion.mavlink.clocks import VehicleClock
    from companion.mavlink.flight_runner import FlightReport, camera_video, open_companion_link, run_flight
    from companion.mavlink.link import VehicleLink

    opts = replace(options or HitlOptions(), **overrides)
    vehicle = scenario.vehicle()
    rate = float(opts.rate_hz or scenario.controller_rate_hz)
    out_dir = Path(opts.out_dir) if opts.out_dir is not None else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    schedule = _schedule_of(scenario, opts.is_schedule)
    # companion side first, so that the vehicle's first heartbeat is received
    link = await open_companion_link("udpin://127.0.0.1:0",
                                     tlog_path=(out_dir / "flight.tlog") if out_dir is not None else None)
    side = HitlVehicle(scenario, vehicle, opts, rate, link)
    # a thesis scenario's metrics are its window's (the thesis's run); a schedule's are the whole flight's
    report = FlightReport(out_dir, vehicle, scenario=scenario.name, maneuver_end_s=scenario.maneuver_end_s,
                          duration_s=scenario.duration_s,
                          window_end_s=None if opts.is_schedule else scenario.duration_s,
                          plots=opts.plots, video=opts.video, progress_metrics={"scenario": scenario.name})
    try:
        await side.start()
        video = camera_video(report, side.camera) if side.frames is not None else None
        config = _flight_config(scenario, vehicle, opts, rate, side, video)
    except Exception:
        await side.close()
        raise
    vlink = VehicleLink(link, g=vehicle.gravity_m_s2)
    vlink.start()
    side.mark_start()
    return await run_flight(vlink, schedule, config, VehicleClock(vlink), report, side, video=video, name="hitl")


def _schedule_of(scenario, is_schedule: bool):
    """The scenario's schedule, or None for one without maneuvers (Sims 1 and 4: the companion holds the
    start position for the scenario's duration)."""
    schedule = scenario.schedule
    if schedule is None and is_schedule:
        raise ValueError(f"{scenario.source}: a schedule needs at least one [[maneuver]]")
    return schedule


def _vehicle_config(scenario, opts: HitlOptions, rate_hz: float, port: int):
    """The emulated vehicle's ``VehicleConfig``: on loopback to the companion's ``port``, lockstep or at
    ``speed``; a scenario's initial state starts when the companion takes OFFBOARD (Algorithm 3)."""
    from sim_bridge.vehicle.vehicle import VehicleConfig
    cam = dict(scenario.camera)
    cam_cfg = {}
    for key, name in (("rate_hz", "camera_rate_hz"), ("noise_std_tan", "camera_noise_std_tan"),
                      ("dropout_probability", "camera_dropout_probability"), ("seed", "camera_seed")):
        if key in cam:
            cam_cfg[name] = cam[key]
    scenario_start = not opts.is_schedule
    return VehicleConfig(links=(f"udpout://127.0.0.1:{port}",), lockstep=opts.speed is None,
                         speed=opts.speed or 1.0, rate_hz=rate_hz, plant_config=scenario.plant_config(),
                         gains_path=scenario.gains_file,
                         params=({"MPC_XY_VEL_MAX": HITL_XY_VEL_MAX_M_S} if opts.vehicle_params is None
                                 else dict(opts.vehicle_params)),
                         start=opts.start, autopilot=opts.autopilot,  # default the thesis's: airborne, its cascade
                         initial_state_on_offboard=scenario_start,
                         quad_velocity_m_s=tuple(scenario.quad_velocity_m_s) if scenario_start else (0.0, 0.0, 0.0),
                         payload_relative_velocity_m_s=(tuple(scenario.payload_relative_velocity_m_s)
                                                        if scenario_start else (0.0, 0.0, 0.0)),
                         **cam_cfg)


def _flight_config(scenario, vehicle, opts: HitlOptions, rate_hz: float, side: HitlVehicle, video):
    """The companion's FlightConfig for hitl: the scenario's gains, window and start, the evaluation
    channel (DEBUG_VECT, the true payload) asked for, the link watchdog of lockstep."""
    from pymavlink.dialects.v20 import common as mavlink2

    from companion.mavlink.flight_config import FlightConfig
    from companion.mavlink.link import DEFAULT_RATES_HZ
    rates = dict(DEFAULT_RATES_HZ)
    rates.pop(mavlink2.MAVLINK_MSG_ID_LANDING_TARGET, None)        # sim_bridge: SLG_CAM_RATE sets it
    rates[mavlink2.MAVLINK_MSG_ID_DEBUG_VECT] = rate_hz               # true payload, evaluation only
    sim, out_dir = side.sim, opts.out_dir
    return FlightConfig(vehicle=vehicle, output="motors" if opts.output == "actuator" else opts.output,
                        controller=opts.controller, rate_hz=rate_hz,
                        gains=scenario.gains_file, model_scale=scenario.model_scale,
                        duration_s=scenario.duration_s, status=opts.status, status_stream=opts.status_stream,
                        **({"link_timeout_s": LOCKSTEP_LINK_TIMEOUT_S} if opts.speed is None else {}),
                        telemetry_rates_hz=rates, shaper_period_s=vehicle.swing_period_s,
                        camera_frame_hook=video.add if video is not None else None,
                        label=f"hitl {scenario.name}", force=opts.force, arm=opts.arm, land=opts.land,
                        camera_source=side.frames, camera=side.camera, shaped_stop=opts.shaped_stop,
                        camera_measurement=opts.measurement, camera_estimator=opts.estimator,
                        check_start_velocity_m_s=None if opts.is_schedule else tuple(scenario.quad_velocity_m_s),
                        # history.csv streamed as it is recorded (constant memory, survives a kill)
                        history_path=(Path(out_dir) / "history.csv") if out_dir is not None else None,
                        start_gate=None if opts.is_schedule else
                        (lambda tel: sim.scenario_start_t_s is not None and tel.t_s >= sim.scenario_start_t_s - 1e-9))


class LockstepDriver:
    """``--speed max``: after each vehicle tick, wait for the companion's command computed from that tick's
    telemetry (its time stamp); until the companion streams, run at about real time."""

    def __init__(self, sim):
        self.sim = sim
        self.got_setpoint = asyncio.Event()
        self.last_command_t_s = -1.0
        self.stopped = asyncio.Event()

    def on_vehicle_message(self, msg, _link) -> None:
        mtype = msg.get_type()
        if mtype in SETPOINT_TYPES:
            # the companion stamps each command with the telemetry time it was computed from
            t_cmd = msg.time_usec * 1e-6 if mtype == "SET_ACTUATOR_CONTROL_TARGET" else msg.time_boot_ms * 1e-3
            self.last_command_t_s = max(self.last_command_t_s, t_cmd)
            self.got_setpoint.set()

    async def run(self) -> None:
        sim, streaming = self.sim, False
        while not self.stopped.is_set():
            await sim.advance(sim.dt)
            t_now = sim.time_s
            deadline = time.monotonic() + (0.25 if streaming else 0.01)
            while self.last_command_t_s < t_now - 5e-4 and not self.stopped.is_set():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self.got_setpoint.clear()
                try:
                    await asyncio.wait_for(self.got_setpoint.wait(), remaining)
                except asyncio.TimeoutError:
                    break
            if self.last_command_t_s >= t_now - 5e-4:
                streaming = True


class HitlVehicle:
    """hitl's side of the flight (``companion.mavlink.flight_runner.FlightSide``): the emulated vehicle
    (``SimVehicle``) on loopback UDP, in lockstep (:class:`LockstepDriver`) or free at ``speed``; with
    ``payload_source = "image"`` its rendered camera as MJPEG, opened by the companion (``frames``); and the
    vehicle's truth the flight is judged by (:meth:`metrics`)."""

    def __init__(self, scenario, vehicle, opts: HitlOptions, rate_hz: float, link):
        from companion.mavlink.tasks import ErrorCounts
        from sim_bridge.vehicle.vehicle import SimVehicle
        self.scenario, self.vehicle, self.opts, self.link = scenario, vehicle, opts, link
        self.sim = SimVehicle(vehicle, _vehicle_config(scenario, opts, rate_hz, link.local_address[1]))
        if opts.speed is None:   # lockstep: tlog stamps in vehicle time, so log tools show the flight's true duration
            # UTC base + the vehicle's own time (docs/logs.md: a wall-clock base once gave 1970 dates)
            from companion.flightlog import utc_plus_vehicle_time
            link.set_tlog_clock(utc_plus_vehicle_time(lambda: self.sim.time_s))
        self.driver = LockstepDriver(self.sim)
        self.driver_task: asyncio.Task | None = None
        self.driver_errors = ErrorCounts()
        self.server = self.frames = self.cam_render = None
        self.camera = opts.camera
        self.wall0_s = self.vehicle_t0_s = 0.0
        self.wall_s = math.nan

    async def start(self) -> None:
        """The vehicle started (and its lockstep driver); its camera stream opened by the companion."""
        self.sim.add_listener(self.driver.on_vehicle_message)
        await self.sim.start()
        self.driver_task = asyncio.create_task(self.driver.run()) if self.opts.speed is None else None
        if self.opts.payload_source == "image":
            await self._open_camera_stream()
        elif self.opts.payload_source != "camera":
            raise ValueError(f"payload_source must be 'camera' or 'image', got {self.opts.payload_source!r}")

    async def _open_camera_stream(self) -> None:
        from companion.vision.camera_model import CameraConfig
        from companion.vision.source import CameraSourceError, open_source
        from sim_bridge.camera.stream import MjpegServer, attach_image_camera
        self.camera = self.camera if self.camera is not None else CameraConfig.from_toml()
        self.server = MjpegServer(jpeg_quality=self.camera.sensor.jpeg_quality)
        await self.server.start()
        self.cam_render = attach_image_camera(self.sim, self.camera, self.server, threaded=self.opts.speed is not None)
        try:     # the companion opens the camera like a real one, before the flight (the vehicle ticks meanwhile)
            self.frames = await asyncio.get_running_loop().run_in_executor(None, open_source, self.server.url)
        except CameraSourceError as exc:
            raise ValueError(f"camera: {exc}") from None

    def started(self, flight) -> None:
        pass

    def mark_start(self) -> None:
        """The flight starts now: wall and vehicle time of the real-time factor."""
        self.wall0_s, self.vehicle_t0_s = time.perf_counter(), self.sim.time_s

    async def close(self) -> None:
        self.driver.stopped.set()
        if self.driver_task is not None:
            try:
                await self.driver_task
            except Exception as exc:     # the flight's result stands; the error is counted in the metrics
                self.driver_errors.record("driver", exc)
        await self.sim.stop()
        if self.frames is not None:
            self.frames.close()
        if self.server is not None:
            getattr(self.cam_render, "executor", None) and self.cam_render.executor.shutdown(wait=True)
            await self.server.stop()
        self.link.close()
        self.wall_s = time.perf_counter() - self.wall0_s

    def metrics(self, result) -> dict:
        """The vehicle's side of the flight: its clock against the wall, its mode and counters, the payload
        estimate against its true payload, the camera stream's counts."""
        sim, wall, scenario = self.sim, self.wall_s, self.scenario
        vehicle_s = sim.time_s - self.vehicle_t0_s
        extra = {"wall_time_s": wall, "vehicle_final_mode": sim.autopilot.mode,
                 "vehicle_setpoints_rejected": sim.counters.setpoints_rejected,
                 "hitl_speed": "max (lockstep)" if self.opts.speed is None else self.opts.speed,
                 # vehicle seconds per wall second over the flight; free-running, below `speed` when the
                 # machine cannot run both sides that fast (the vehicle then drops its backlog: overruns)
                 "hitl_real_time_factor": vehicle_s / wall if wall > 0 else float("nan"),
                 "vehicle_clock_overruns": sim.counters.overruns,
                 **{f"hitl_{k}": v for k, v in self.driver_errors.as_metrics().items()},
                 **_estimate_errors(result.history, self.vehicle,
                                    None if self.opts.is_schedule else scenario.duration_s)}
        if self.server is not None:
            extra.update({"camera_stream_frames_published": self.server.frames_published,
                          "camera_stream_frames_skipped": self.server.frames_skipped,
                          "camera_render_frames_busy": getattr(self.cam_render, "frames_busy", 0)})
        if "maneuver_swing_periods_s" in result.counters:      # adaptive shaping: the truth beside the estimate
            extra["true_swing_period_s"] = round(self.vehicle.swing_period_s, 4)
        return extra


def hitl_options(args: argparse.Namespace, out: Path, speed: float | None, is_schedule: bool,
                 camera) -> HitlOptions:
    """:class:`HitlOptions` of hitl's command line."""
    return HitlOptions(controller=args.controller, output=args.output, out_dir=out, speed=speed,
                       rate_hz=args.rate_hz, status=not args.quiet, plots=not args.no_plots,
                       is_schedule=is_schedule, payload_source=args.payload_source, camera=camera,
                       measurement=args.measurement, estimator=args.estimator, video=args.video,
                       force=args.force, shaped_stop=args.stop == "shaped")


def run(args: argparse.Namespace) -> int:
    from companion.mavlink.flight_runner import command_exit_code
    from sim_bridge.hitl.px4 import AUTOPILOT, parse_autopilot, run_px4_sitl
    try:
        speed = parse_speed(args.speed)
        scenario, is_schedule = load_target(args.target)
        autopilot, launcher = parse_autopilot(getattr(args, "autopilot", "sim"))
        if autopilot == AUTOPILOT and (args.payload_source != "camera" or args.video):
            raise ValueError("--autopilot px4-sitl takes the payload camera angles (--payload-source camera), no --video")
    except ValueError as exc:
        print(f"slungload hitl: {exc}", file=sys.stderr)
        return 2
    name = Path(args.target).stem if not is_schedule else scenario.name
    from companion.run_dir import run_dir
    out = run_dir(args.out, "hitl", name, args.controller, args.output)
    print(f"slungload hitl: {scenario.name} with Controller {args.controller}, output {args.output}, "
          f"speed {args.speed}, over MAVLink/UDP on loopback"
          + (" to a real PX4 SITL on px4-sim" if autopilot == AUTOPILOT else "") + f" -> {out}",
          file=sys.stderr, flush=True)
    camera = None
    if args.payload_source == "image":
        from companion.vision.camera_model import CameraConfig
        try:
            camera = CameraConfig.from_toml(args.camera_file)
        except ValueError as exc:
            print(f"slungload hitl: {exc}", file=sys.stderr)
            return 2
    if autopilot == AUTOPILOT:     # real PX4 SITL beside `fly` (its own process, the same flight runner)
        def px4() -> int:
            code, metrics = run_px4_sitl(args, scenario, is_schedule, out, launcher,
                                         say=lambda text: print(text, file=sys.stderr, flush=True))
            return _report(args, scenario, is_schedule, metrics, code, None, out)
        return command_exit_code("hitl", px4, refused=(ValueError, OSError), say_interrupted=False)

    def in_process() -> int:
        result, metrics = asyncio.run(run_hitl(scenario, hitl_options(args, out, speed, is_schedule, camera)))
        return _report(args, scenario, is_schedule, metrics, result.exit_code, speed, out)
    return command_exit_code("hitl", in_process, refused=(ValueError,), say_interrupted=False)


def _report(args, scenario, is_schedule, metrics, exit_code, speed, out) -> int:
    """hitl's summary lines (and the comparison run for a scenario); returns ``exit_code``."""
    keys = ("max_swing_deg", "residual_swing_deg", "time_to_damp_1deg_s", "max_xy_error_m", "rms_xy_error_m",
            "stable")
    print(f"hitl  {scenario.name} {args.controller}/{args.output}: "
          + ", ".join(f"{k} = {_fmt(metrics.get(k))}" for k in keys))
    print(f"      jitter p50 {_fmt(metrics.get('jitter_p50_ms'))} ms, p99 {_fmt(metrics.get('jitter_p99_ms'))} ms "
          f"(wall clock, vehicle-clock ticks), camera fallback {_fmt(metrics.get('camera_fallback_fraction'))}, "
          f"wall {_fmt(metrics.get('wall_time_s'))} s")
    if args.payload_source == "image":
        print(f"      camera: detection rate {_fmt(metrics.get('camera_detection_rate'))}, latency mean "
              f"{_fmt(metrics.get('camera_latency_mean_ms'))} ms (vehicle clock), estimate error "
              f"{_fmt(metrics.get('payload_estimate_error_rms_m'))} m RMS, swing "
              f"{_fmt(metrics.get('swing_estimate_error_rms_deg'))} deg RMS")
    rtf = metrics.get("hitl_real_time_factor")
    ticks, skipped = metrics.get("loop_ticks") or 0, metrics.get("loop_overruns") or 0
    if speed is not None and ((rtf is not None and rtf < 0.9 * speed) or skipped > 0.05 * (ticks + skipped)):
        print(f"slungload hitl: warning: at --speed {speed:g} the vehicle ran at {_fmt(rtf)}x real time "
              f"({metrics.get('vehicle_clock_overruns', 0)} backlogs dropped) and the companion skipped "
              f"{skipped} of {ticks + skipped} control ticks: this machine cannot run both sides that fast, so "
              "commands came late. A lower --speed, or 'max' (lockstep), flies the timing the flight was "
              "designed for.", file=sys.stderr)
    if metrics.get("thesis_window_end_s") is not None:       # the scenario's window ended moving: stopped after it
        print(f"      metrics above over the thesis window (0-{_fmt(metrics['thesis_window_end_s'])} s); then "
              + (f"shaped stop {metrics.get('stop_shaper')} of {_fmt(metrics.get('stop_duration_s'))} s from "
                 f"{_fmt(metrics.get('stop_start_speed_m_s'))} m/s at t = {_fmt(metrics.get('stop_start_s'))} s: "
                 f"{_fmt(metrics.get('stop_distance_m'))} m, peak tilt {_fmt(metrics.get('stop_peak_tilt_deg'))} deg, "
                 f"swing {_fmt(metrics.get('stop_peak_swing_deg'))} deg, residual "
                 f"{_fmt(metrics.get('stop_residual_swing_deg'))} deg"
                 if metrics.get("stop_mode") == "shaped" else
                 f"no shaped stop ({metrics.get('stop_refused') or 'off'})")
              + f"; handed back at {_fmt(metrics.get('handback_speed_m_s'))} m/s")
    if metrics.get("px4_console"):
        print(f"      PX4 SITL instance {metrics.get('px4_sitl_instance')}: console {metrics['px4_console']}, "
              f"ULog {', '.join(metrics.get('px4_ulog') or []) or 'none'}")
    interrupted = exit_code == 130          # Ctrl-C: report it, no comparison run
    # no comparison for px4-sitl: PX4 flew the scenario's schedule from a hover, not from its initial state
    if (not args.no_compare and not interrupted and not is_schedule and args.controller in CONTROLLERS
            and not metrics.get("px4_console")):
        from companion.flightlog import write_json
        from sim_bridge.sim.scenario import simulate
        sim = simulate(scenario.replace(payload_source="camera"), args.controller).metrics
        print(f"sim   {scenario.name} {args.controller}/camera: "
              + ", ".join(f"{k} = {_fmt(sim.get(k))}" for k in keys))
        write_json(out / "comparison.json", {"hitl": metrics, "sim_camera": sim,
                                             "delta_max_swing_deg": _delta(metrics, sim, "max_swing_deg"),
                                             "delta_max_xy_error_m": _delta(metrics, sim, "max_xy_error_m")})
    if not metrics.get("px4_console"):          # px4-sitl: fly printed its own summary already
        from companion.mavlink.flight_safety import summary_lines
        for line in summary_lines(metrics):
            print(line, file=sys.stderr)
    return exit_code


def _estimate_errors(hist, vehicle, window_end_s: float | None = None) -> dict:
    """Payload estimate vs the simulator's true payload (DEBUG_VECT evaluation channel) over the flight
    (a thesis scenario: over its window, as the thesis's metrics)."""
    import numpy as np

    if not hist or "payload_est_x_m" not in hist or "payload_x_m" not in hist:
        return {}
    if window_end_s is not None:
        keep = np.asarray(hist["t_s"], dtype=float) <= float(window_end_s) + 1e-6
        cols = ("swing_angle_est_deg", "swing_angle_deg", "camera_ok",
                *(f"payload_est_{a}_m" for a in "xyz"), *(f"payload_{a}_m" for a in "xyz"),
                *(f"payload_est_v{a}_m_s" for a in "xyz"), *(f"payload_v{a}_m_s" for a in "xyz"))
        hist = {k: np.asarray(hist[k])[keep] for k in cols}
    est = np.column_stack([hist[f"payload_est_{a}_m"] for a in "xyz"])
    true = np.column_stack([hist[f"payload_{a}_m"] for a in "xyz"])
    vest = np.column_stack([hist[f"payload_est_v{a}_m_s"] for a in "xyz"])
    vtrue = np.column_stack([hist[f"payload_v{a}_m_s"] for a in "xyz"])
    ok = np.all(np.isfinite(true), axis=1) & np.all(np.isfinite(est), axis=1) & (hist["camera_ok"] > 0.5)
    if not ok.any():
        return {}
    e = np.linalg.norm(est[ok] - true[ok], axis=1)
    ev = np.linalg.norm(vest[ok] - vtrue[ok], axis=1)
    ds = hist["swing_angle_est_deg"][ok] - hist["swing_angle_deg"][ok]
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))
    return {"payload_estimate_error_rms_m": rms(e), "payload_estimate_error_max_m": float(e.max()),
            "payload_velocity_estimate_error_rms_m_s": rms(ev), "swing_estimate_error_rms_deg": rms(ds)}


def _delta(a, b, k):
    try:
        return abs(float(a[k]) - float(b[k]))
    except (TypeError, KeyError, ValueError):
        return None


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)
