"""``slungload fly``: fly a maneuver schedule on a PX4 vehicle from the companion computer."""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

HELP = "fly a maneuver schedule offboard (PX4 over MAVLink): setpoints, attitude or actuator commands"
DESCRIPTION = """Fly SCHEDULE.toml (thesis Algorithm 4) on a PX4 vehicle over MAVLink.

Sequence: wait for the heartbeat, read AUTOPILOT_VERSION (an output level the
vehicle cannot take is refused here, exit 2, before anything arms), request
telemetry (SET_MESSAGE_INTERVAL); with --arm on the ground: wait until the
vehicle is ready to arm (HEARTBEAT system status, SYS_STATUS pre-arm checks,
HOME_POSITION, GPS 3D fix; at most --ready-timeout-s, printing what it waits
for), arm (retried while the vehicle answers TEMPORARILY_REJECTED), take off
(AUTO.TAKEOFF to MIS_TAKEOFF_ALT); pre-stream setpoints at the current
position, switch to OFFBOARD, fly the schedule planned from the measured
state, hold, hand back to HOLD (or LAND with --land: fly then waits until the
vehicle reports landed in EXTENDED_SYS_STATE and disarms, and exits 0).
Every height (pre-flight check, envelope, status line, history, metrics) is
measured from home (HOME_POSITION; else the takeoff point), not from PX4's EKF
origin; metrics.json records the origin's offset (ekf_origin_height_above_home_m).

--output setpoint   SET_POSITION_TARGET_LOCAL_NED (shaped position/velocity/acceleration);
                    PX4's own controllers track it. Current PX4.
--output attitude   Controller stages on the companion -> SET_ATTITUDE_TARGET
                    (attitude, flatness body rates, thrust). Current PX4.
--output actuator   all of the controller incl. allocation -> SET_ACTUATOR_CONTROL_TARGET
                    group 0 as PX4 v1.13's mixer reads it: normalised roll, pitch, yaw
                    torque and thrust that make its --mixer drive each motor at the
                    pulse Controller C asked for (companion/mavlink/output_mapping.py).
                    PX4 >= 1.14 removed the message: refused, exit 2; a v1.13 built with
                    lockstep drops it: found on the ground before arming, exit 2.
--output motors     the same controller, group 0 = per-motor commands (controls[i] =
                    motor i): for targets that take them (a passthrough mixer, serve).

Payload state comes from the downward camera (LANDING_TARGET), eqs. (5.1)-(5.10), or with
--camera SOURCE from camera images: SOURCE is anything cv2.VideoCapture opens (a device such
as /dev/video0 or 0, a video file, an RTSP/UDP/GStreamer URL) or an MJPEG http:// stream
(`slungload serve --camera-stream`); the ArUco marker on the payload is detected with the
calibration of --camera-file (docs/camera.md). A source that cannot be opened is refused
(exit 2) before anything is sent to the vehicle.
Before anything is streamed, the schedule is checked (slungload check, with the PX4
limits read from the vehicle): a schedule that fails is refused, exit 2, unless --force.
In flight: a replan failing the same check -> hold, exit 5; an envelope breach -> HOLD
(or LAND), exit 6; telemetry silent > 0.5 s -> HOLD and exit 3 ("link lost"); this process
stalled -> exit 8; Ctrl-C -> hold position, leave OFFBOARD (HOLD), exit 130; vehicle leaving
OFFBOARD -> exit 4 with its STATUSTEXT; flown but not stable -> exit 7.
Every flight writes DIR/flight.tlog, history.csv, metrics.json and plots.

connection URLs: udpin://0.0.0.0:14540 (default, PX4 SITL's offboard port),
udpout://HOST:PORT, tcp://HOST:PORT, serial:///dev/ttyACM0:921600
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """fly's options; those that are FlightConfig's take its defaults (``flight_default``: written once)."""
    from companion.mavlink.flight_config import flight_default, stop_default
    p.add_argument("schedule", help="maneuver schedule TOML (see companion/data/example_schedule.toml)")
    p.add_argument("--connect", default="udpin://0.0.0.0:14540", metavar="URL",
                   help="MAVLink connection URL (default: %(default)s)")
    p.add_argument("--payload-link", metavar="URL",
                   help="separate link carrying the payload camera (LANDING_TARGET), e.g. from slungload px4-sim: "
                        "udpin://0.0.0.0:14541 (default: the camera comes on --connect). With --clock vehicle "
                        "fly reports its progress on it: one SYSTEM_TIME per control tick (time_boot_ms = the "
                        "vehicle time of the tick just finished), which px4-sim --pace-companion waits for")
    p.add_argument("--output", choices=("setpoint", "attitude", "actuator", "motors"),
                   default=str(flight_default("output")),
                   help="what the companion sends (default: %(default)s)")
    p.add_argument("--mixer", choices=("quad_w", "quad_x"), default=flight_default("px4_mixer"),
                   help="with --output actuator: the PX4 v1.13 mixer the vehicle flies with (quad_w: v1.13 SITL "
                        "iris; quad_x: airframe 4001) (default: %(default)s)")
    p.add_argument("--controller", choices=("A", "B", "C", "D", "E"), default=flight_default("controller"),
                   help="controller for --output attitude/actuator: A, B, C (geometric, ch. 3) or "
                        "D, E (MPC, ch. 4) (default: %(default)s)")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: the shipped Pelican, Table 3.1)")
    p.add_argument("--gains", metavar="FILE", help="controller gains TOML (default: Table 3.2)")
    p.add_argument("--log", metavar="DIR", help="log directory (default: runs/fly-SCHEDULE-OUTPUT, "
                   "numbered -2, -3, ... instead of overwriting an earlier flight's)")
    p.add_argument("--arm", action="store_true",
                   help="arm the vehicle after entering OFFBOARD (accepted by an armed vehicle, as PX4 does)")
    p.add_argument("--land", action="store_true",
                   help="hand back to LAND instead of HOLD at the end, and wait until the vehicle reports "
                        "landed (EXTENDED_SYS_STATE) and disarms")
    p.add_argument("--ready-timeout-s", type=float, default=flight_default("ready_timeout_s"),
                   help="with --arm on the ground: longest wait for the vehicle to be ready to arm and for arming "
                        "to stop being TEMPORARILY_REJECTED [s] (PX4 needs about 10 s after boot) "
                        "(default: %(default)s)")
    p.add_argument("--land-timeout-s", type=float, default=flight_default("land_timeout_s"),
                   help="with --land: longest wait for landed and disarmed [s] (default: %(default)s)")
    p.add_argument("--rate-hz", type=float, default=flight_default("rate_hz"),
                   help="control task rate [Hz] (default: %(default)s)")
    p.add_argument("--hold-s", type=float, default=flight_default("hold_s"),
                   help="hold at the end of the schedule before handing back [s] (default: %(default)s)")
    p.add_argument("--stop", choices=("shaped", "hold"), default=stop_default(),
                   help="how the flight stops when it must stop moving (a schedule ending moving, the first Ctrl-C, "
                        "a refused replan, on_breach = \"STOP\"): a shaped stop to rest, then HOLD, or HOLD at once "
                        "(PX4 brakes) (default: %(default)s)")
    p.add_argument("--baud", type=int, default=57600,
                   help="baud rate of a serial device given without one (/dev/ttyACM0) (default: %(default)s)")
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key file (64 hex digits or 32 bytes)")
    p.add_argument("--clock", choices=("wall", "vehicle"), default="wall",
                   help="time base of the control task: this computer's clock (real vehicles) or the "
                        "vehicle's telemetry time (simulators running faster than real time)")
    p.add_argument("--force", action="store_true",
                   help="fly a schedule that fails the pre-flight check anyway (loudly; the envelope monitor stays on)")
    p.add_argument("--realtime-priority", type=int, default=0, metavar="PRIO",
                   help="ask for SCHED_FIFO priority PRIO (1-99; needs CAP_SYS_NICE) for the control loop's "
                        "timing on a busy computer (default 0: normal scheduling)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.add_argument("--video", action="store_true", help="also write scene.mp4 (third-person view from the log) "
                   "and, with --camera, camera.mp4 (camera view with the detection overlay) in the log directory")
    p.add_argument("--camera", metavar="SOURCE", help="payload from camera images: a cv2.VideoCapture source "
                   "(device, file, URL) or an MJPEG http:// stream, instead of LANDING_TARGET")
    from companion.vision.options import add_image_payload_arguments
    add_image_payload_arguments(p, "with --camera")


class ProgressReport:
    """Companion-paced lockstep: how far (vehicle time) this companion has got, told on the payload link.

    One MAVLink SYSTEM_TIME per report (``time_unix_usec`` this computer's UTC, ``time_boot_ms`` the
    vehicle time [ms]), to whoever sends the payload camera (``slungload px4-sim --pace-companion``
    holds its physics, and so PX4, within a small lead of it). While the control loop runs, each
    finished tick is reported with the tick's vehicle time (:meth:`tick`, from the vehicle clock);
    before its first tick (connect, readiness, arming, takeoff) and once it has not ticked for
    :data:`IDLE_AFTER_S` (landing, the end), the time of the newest state read from the vehicle
    (:meth:`on_vehicle_message`, at most one report per 5 ms of vehicle time).
    """

    #: wall seconds without a tick after which the control loop counts as stopped
    IDLE_AFTER_S = 0.5

    def __init__(self, payload_link, vlink):
        self.payload_link, self.vlink = payload_link, vlink
        self.last_ms = -1
        self.ticks = 0
        self._tick_wall_s = -float("inf")

    def _send(self, t_s: float) -> None:
        ms = max(0, int(t_s * 1000.0 + 1e-6)) & 0xFFFFFFFF
        self.last_ms = ms
        self.payload_link.send(self.payload_link.mav.system_time_encode(int(time.time() * 1e6), ms))

    def tick(self, t_s: float) -> None:
        """The control tick due at vehicle time ``t_s`` has finished."""
        self.ticks += 1
        self._tick_wall_s = time.monotonic()
        self._send(t_s)

    def on_vehicle_message(self, msg) -> None:
        """Outside the control loop: the newest state read so far."""
        if time.monotonic() - self._tick_wall_s < self.IDLE_AFTER_S:
            return
        t = self.vlink.telemetry.t_s
        if math.isfinite(t) and int(t * 1000.0) >= self.last_ms + 5:      # 5 ms newer than the last report
            self._send(t)


def run(args: argparse.Namespace) -> int:
    import asyncio
    from companion.mavlink.flight_runner import command_exit_code
    return command_exit_code("fly", lambda: asyncio.run(_main(args)))


def flight_config(args: argparse.Namespace, vehicle, **side) -> Any:
    """The FlightConfig of fly's options (their defaults are FlightConfig's); ``side``: what fly opened
    (camera source, camera file, history path)."""
    from companion.mavlink.flight_config import FlightConfig
    return FlightConfig(vehicle=vehicle, output=args.output, controller=args.controller,
                        rate_hz=args.rate_hz, gains=args.gains, arm=args.arm, land=args.land,
                        land_timeout_s=args.land_timeout_s, ready_timeout_s=args.ready_timeout_s,
                        hold_s=args.hold_s, status=not args.quiet, camera_measurement=args.measurement,
                        camera_estimator=args.estimator, force=args.force, px4_mixer=args.mixer,
                        shaped_stop=args.stop == "shaped", **side)


@dataclass(frozen=True)
class FlyPlan:
    """What fly read before it talks to the vehicle: all of it checked (a refusal is exit 2)."""

    vehicle: Any
    schedule: Any
    signing_key: bytes | None
    config: Any
    log_dir: Path
    #: ``--camera``: the camera file and the opened frame source (else None)
    camera: Any = None
    frames: Any = None


async def _plan(args: argparse.Namespace) -> FlyPlan:
    """Vehicle, schedule, signing key, camera (opened before the link: a camera that cannot be opened stops
    fly before anything is armed), FlightConfig and log directory; raises ValueError/OSError to refuse."""
    from companion.mavlink.transport import parse_signing_key
    from companion.params import VehicleParams
    from companion.run_dir import run_dir
    from companion.schedule import load_schedule
    frames = None
    try:
        vehicle = VehicleParams.from_toml(args.vehicle)
        schedule = load_schedule(args.schedule, period_s=vehicle.swing_period_s, g=vehicle.gravity_m_s2)
        key = parse_signing_key(args.signing_key) if args.signing_key else None
        camera = None
        if args.camera:
            from companion.vision.camera_model import CameraConfig
            from companion.vision.source import CameraSourceError, open_source_async
            camera = CameraConfig.from_toml(args.camera_file)
            try:
                frames = await open_source_async(args.camera)     # Ctrl-C closes it at once
            except CameraSourceError as exc:
                raise ValueError(f"--camera {exc}") from None
        log_dir = run_dir(args.log, "fly", Path(args.schedule).stem, args.output)
        # history.csv streamed as recorded (constant memory, survives a kill)
        config = flight_config(args, vehicle, camera_source=frames, camera=camera,
                               history_path=log_dir / "history.csv")
    except (ValueError, OSError):
        if frames is not None:
            frames.close()
        raise
    return FlyPlan(vehicle, schedule, key, config, log_dir, camera, frames)


class FlyLinks:
    """fly's side of the flight (``flight_runner.FlightSide``): the vehicle link, the payload link (with
    ``--clock vehicle`` the progress reports of companion-paced lockstep), the camera source."""

    def __init__(self, args: argparse.Namespace, plan: FlyPlan, link, vlink, payload_link):
        self.args, self.plan = args, plan
        self.link, self.vlink, self.payload_link = link, vlink, payload_link

    @classmethod
    async def open(cls, args: argparse.Namespace, plan: FlyPlan) -> FlyLinks:
        """``--connect`` and ``--payload-link`` opened, the vehicle link on the first (not started yet);
        ValueError/OSError naming the URL: refused."""
        from companion.mavlink.flight_runner import open_companion_link
        from companion.mavlink.link import VehicleLink
        link = await open_companion_link(args.connect, tlog_path=plan.log_dir / "flight.tlog",
                                         signing_key=plan.signing_key, baud=args.baud)
        vlink = VehicleLink(link, g=plan.vehicle.gravity_m_s2)
        tlog_clock = None
        if args.clock == "vehicle":     # tlogs stamped UTC base + vehicle time, as PX4's (log tools: true duration)
            from companion.flightlog import utc_plus_vehicle_time
            tlog_clock = utc_plus_vehicle_time(lambda: vlink.telemetry.t_s)
            link.set_tlog_clock(tlog_clock)
        payload_link = None
        if args.payload_link:
            try:
                payload_link = await open_companion_link(args.payload_link, tlog_path=plan.log_dir / "payload.tlog",
                                                         tlog_clock=tlog_clock)
            except (ValueError, OSError) as exc:
                link.close()
                raise OSError(f"cannot open --payload-link {args.payload_link}: {exc}") from None
            payload_link.add_listener(vlink.camera_message)
        return cls(args, plan, link, vlink, payload_link)

    def clock(self):
        """The control task's clock: this computer's, or (``--clock vehicle``) the vehicle's; with a payload
        link each finished tick is reported on it (:class:`ProgressReport`)."""
        from companion.mavlink.clocks import RealtimeClock, VehicleClock
        if self.args.clock != "vehicle":
            return RealtimeClock()
        report = None
        if self.payload_link is not None:
            report = ProgressReport(self.payload_link, self.vlink)
            self.link.add_listener(report.on_vehicle_message)
        return VehicleClock(self.vlink, progress=report.tick if report else None)

    def stamp_frames(self) -> None:
        """Camera frames without a sender's vehicle-time stamp are stamped on arrival with the vehicle time
        estimated from the latest telemetry; those queued before the link was up are dropped."""
        frames, vlink = self.plan.frames, self.vlink
        if frames is not None:
            frames.clock = lambda: vlink.telemetry.t_s + (time.monotonic() - vlink.last_state_monotonic)
            frames.poll()

    def started(self, flight) -> None:
        args, local = self.args, self.link.local_address
        print(f"slungload fly: {args.schedule} on {args.connect}"
              + (f" [local {local[0]}:{local[1]}]" if local else "") + f", output {args.output}"
              + (f", controller {args.controller}" if args.output != "setpoint" else "")
              + f", logging to {self.plan.log_dir}", file=sys.stderr, flush=True)

    async def close(self) -> None:
        self.link.close()
        if self.payload_link is not None:
            self.payload_link.close()
        if self.plan.frames is not None:
            self.plan.frames.close()

    def metrics(self, result) -> dict[str, Any]:
        return {}


async def _main(args: argparse.Namespace) -> int:
    import companion.flightlog  # noqa: F401  (imported now: an aborted flight must write its log fast)
    import companion.metrics  # noqa: F401
    from companion.mavlink.flight_runner import FlightReport, camera_video, print_summary, run_flight
    try:
        plan = await _plan(args)
    except (ValueError, OSError) as exc:
        print(f"slungload fly: {exc}", file=sys.stderr)
        return 2
    plan.log_dir.mkdir(parents=True, exist_ok=True)
    try:
        side = await FlyLinks.open(args, plan)
    except (ValueError, OSError) as exc:   # both name the URL (and the port, with a hint)
        if plan.frames is not None:
            plan.frames.close()
        print(f"slungload fly: {exc}", file=sys.stderr)
        return 2
    side.vlink.start()
    if args.realtime_priority > 0:      # before the clock: under a real-time priority it spins to each deadline
        from companion.mavlink.clocks import request_realtime_priority
        print(f"slungload fly: real-time priority: {request_realtime_priority(args.realtime_priority)}",
              file=sys.stderr, flush=True)
    clock = side.clock()
    side.stamp_frames()
    schedule = plan.schedule
    report = FlightReport(plan.log_dir, plan.vehicle, scenario=Path(args.schedule).stem,
                          maneuver_end_s=schedule.end_time_s, duration_s=schedule.end_time_s + args.hold_s,
                          plots=not args.no_plots, video=args.video, figures_after_failure=False)
    video = camera_video(report, plan.camera) if plan.frames is not None else None
    config = replace(plan.config, camera_frame_hook=video.add) if video is not None else plan.config
    result, metrics = await run_flight(side.vlink, schedule, config, clock, report, side, video=video)
    j = result.jitter
    if "jitter_p50_ms" in j:
        print(f"control loop {j['rate_hz']:g} Hz: jitter p50 {j['jitter_p50_ms']:.2f} ms, "
              f"p99 {j['jitter_p99_ms']:.2f} ms, {int(j['overruns'])} overruns", file=sys.stderr)
    print_summary(metrics)
    return result.exit_code
