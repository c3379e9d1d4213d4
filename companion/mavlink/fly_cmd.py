"""``slungload fly``: fly a maneuver schedule on a PX4 vehicle from the companion computer."""
from __future__ import annotations

import argparse
import math
import sys
import time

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
    p.add_argument("schedule", help="maneuver schedule TOML (see companion/data/example_schedule.toml)")
    p.add_argument("--connect", default="udpin://0.0.0.0:14540", metavar="URL",
                   help="MAVLink connection URL (default: %(default)s)")
    p.add_argument("--payload-link", metavar="URL",
                   help="separate link carrying the payload camera (LANDING_TARGET), e.g. from slungload px4-sim: "
                        "udpin://0.0.0.0:14541 (default: the camera comes on --connect). With --clock vehicle "
                        "fly reports its progress on it: one SYSTEM_TIME per control tick (time_boot_ms = the "
                        "vehicle time of the tick just finished), which px4-sim --pace-companion waits for")
    p.add_argument("--output", choices=("setpoint", "attitude", "actuator", "motors"), default="setpoint",
                   help="what the companion sends (default: %(default)s)")
    p.add_argument("--mixer", choices=("quad_w", "quad_x"), default="quad_w",
                   help="with --output actuator: the PX4 v1.13 mixer the vehicle flies with (quad_w: v1.13 SITL "
                        "iris; quad_x: airframe 4001) (default: %(default)s)")
    p.add_argument("--controller", choices=("A", "B", "C", "D", "E"), default="C",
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
    p.add_argument("--ready-timeout-s", type=float, default=60.0,
                   help="with --arm on the ground: longest wait for the vehicle to be ready to arm and for arming "
                        "to stop being TEMPORARILY_REJECTED [s] (PX4 needs about 10 s after boot) "
                        "(default: %(default)s)")
    p.add_argument("--land-timeout-s", type=float, default=120.0,
                   help="with --land: longest wait for landed and disarmed [s] (default: %(default)s)")
    p.add_argument("--rate-hz", type=float, default=100.0, help="control task rate [Hz] (default: %(default)s)")
    p.add_argument("--hold-s", type=float, default=2.0,
                   help="hold at the end of the schedule before handing back [s] (default: %(default)s)")
    p.add_argument("--stop", choices=("shaped", "hold"), default="shaped",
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
    try:
        return asyncio.run(_main(args))
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


async def _main(args: argparse.Namespace) -> int:
    import asyncio
    from pathlib import Path

    import companion.flightlog  # noqa: F401  (imported now: an aborted flight must write its log fast)
    import companion.metrics  # noqa: F401
    from companion.mavlink.clocks import RealtimeClock, VehicleClock
    from companion.mavlink.flight import Flight
    from companion.mavlink.flight_config import FlightConfig
    from companion.mavlink.flight_report import report_progress, write_flight_logs
    from companion.mavlink.flight_safety import summary_lines
    from companion.mavlink.tasks import cancel_and_reap
    from companion.mavlink.link import COMPANION_COMPONENT_ID, COMPANION_SYSTEM_ID, VehicleLink
    from companion.mavlink.transport import open_link, parse_signing_key
    from companion.params import VehicleParams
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
            try:     # before the link: a camera that cannot be opened stops us before anything is armed
                frames = await open_source_async(args.camera)     # Ctrl-C closes it at once
            except CameraSourceError as exc:
                raise ValueError(f"--camera {exc}") from None
        config = FlightConfig(vehicle=vehicle, output=args.output, controller=args.controller,
                              rate_hz=args.rate_hz, gains=args.gains, arm=args.arm, land=args.land,
                              land_timeout_s=args.land_timeout_s, ready_timeout_s=args.ready_timeout_s,
                              hold_s=args.hold_s, status=not args.quiet, camera_source=frames, camera=camera,
                              camera_measurement=args.measurement, camera_estimator=args.estimator,
                              force=args.force, px4_mixer=args.mixer, shaped_stop=args.stop == "shaped")
        from companion.run_dir import run_dir
        log_dir = run_dir(args.log, "fly", Path(args.schedule).stem, args.output)
    except (ValueError, OSError) as exc:
        if frames is not None:
            frames.close()
        print(f"slungload fly: {exc}", file=sys.stderr)
        return 2
    log_dir.mkdir(parents=True, exist_ok=True)
    config.history_path = log_dir / "history.csv"     # streamed as recorded (constant memory, survives a kill)
    try:
        link = await open_link(args.connect, source_system=COMPANION_SYSTEM_ID,
                               source_component=COMPANION_COMPONENT_ID, signing_key=key,
                               tlog_path=log_dir / "flight.tlog", queue_size=0, baud=args.baud)
    except (ValueError, OSError) as exc:   # both name the URL (and the port, with a hint)
        print(f"slungload fly: {exc}", file=sys.stderr)
        return 2
    vlink = VehicleLink(link, g=vehicle.gravity_m_s2)
    tlog_clock = None
    if args.clock == "vehicle":     # tlogs stamped UTC base + vehicle time, as PX4's logs (log tools: true duration)
        from companion.flightlog import utc_plus_vehicle_time
        tlog_clock = utc_plus_vehicle_time(lambda: vlink.telemetry.t_s)
        link.set_tlog_clock(tlog_clock)
    payload_link = None
    if args.payload_link:
        try:
            payload_link = await open_link(args.payload_link, source_system=COMPANION_SYSTEM_ID,
                                           source_component=COMPANION_COMPONENT_ID,
                                           tlog_path=log_dir / "payload.tlog", queue_size=0, tlog_clock=tlog_clock)
        except (ValueError, OSError) as exc:
            link.close()
            print(f"slungload fly: cannot open --payload-link {args.payload_link}: {exc}", file=sys.stderr)
            return 2
        payload_link.add_listener(vlink.camera_message)
    vlink.start()
    if args.realtime_priority > 0:      # before the clock: under a real-time priority it spins to each deadline
        from companion.mavlink.clocks import request_realtime_priority
        print(f"slungload fly: real-time priority: {request_realtime_priority(args.realtime_priority)}",
              file=sys.stderr, flush=True)
    report = None
    if args.clock == "vehicle" and payload_link is not None:
        report = ProgressReport(payload_link, vlink)
        link.add_listener(report.on_vehicle_message)
    clock = VehicleClock(vlink, progress=report.tick if report else None) if args.clock == "vehicle" else RealtimeClock()
    cam_video = None
    if frames is not None:
        # frames without a sender's vehicle-time stamp are stamped on arrival with the vehicle time
        # estimated from the latest telemetry; those queued before the link was up are dropped
        frames.clock = lambda: vlink.telemetry.t_s + (time.monotonic() - vlink.last_state_monotonic)
        frames.poll()
        if args.video:
            from companion.vision.video import CameraVideo
            cam_video = CameraVideo(log_dir / "camera.mp4", camera.sensor.rate_hz,
                                    (camera.intrinsics.width_px, camera.intrinsics.height_px))
            config.camera_frame_hook = cam_video.add
    try:
        flight = Flight(vlink, schedule, config, clock)
        local = link.local_address
        print(f"slungload fly: {args.schedule} on {args.connect}"
              + (f" [local {local[0]}:{local[1]}]" if local else "") + f", output {args.output}"
              + (f", controller {args.controller}" if args.output != "setpoint" else "")
              + f", logging to {log_dir}", file=sys.stderr, flush=True)
        progress = asyncio.create_task(report_progress(flight, log_dir), name="progress")
        try:
            result = await flight.run()
        finally:
            await cancel_and_reap(progress)
    finally:
        await vlink.stop()
        link.close()
        if payload_link is not None:
            payload_link.close()
        if frames is not None:
            frames.close()
    # a lost link must end the process quickly: no plots then
    plots = not args.no_plots and result.exit_code == 0
    write_flight_logs(result, log_dir, vehicle=vehicle, plots=plots, scenario=Path(args.schedule).stem,
                      maneuver_end_s=schedule.end_time_s, duration_s=schedule.end_time_s + args.hold_s)
    if cam_video is not None:
        cam_video.close()
    if args.video and result.exit_code == 0:
        from companion.vision.video import write_scene_video
        write_scene_video(result.history, log_dir / "scene.mp4", mount_m=vehicle.cables[0].quad_attachment_m,
                          arm_m=vehicle.arm_length_m)
    j = result.jitter
    if "jitter_p50_ms" in j:
        print(f"control loop {j['rate_hz']:g} Hz: jitter p50 {j['jitter_p50_ms']:.2f} ms, "
              f"p99 {j['jitter_p99_ms']:.2f} ms, {int(j['overruns'])} overruns", file=sys.stderr)
    for line in summary_lines(result.metrics):     # its first line is the reason, printed once
        print(line, file=sys.stderr)
    return result.exit_code
