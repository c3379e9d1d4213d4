"""``slungload serve``: run the simulated slung-load vehicle as a PX4-like MAVLink system."""
from __future__ import annotations

import argparse

HELP = "run the simulated slung-load vehicle as a PX4-like MAVLink vehicle (like PX4 SITL)"
DESCRIPTION = """\
Run the quadrotor-slung-load plant behind an emulated PX4 autopilot on MAVLink.

Defaults are those of PX4 SITL: the vehicle sends to udp 127.0.0.1:14540 from
local port 14580 (so a client on udpin://0.0.0.0:14540, e.g. MAVSDK, connects
with no options) and to the ground-station port 14550 from 18570 (QGroundControl).
The vehicle boots like PX4 SITL: on the ground at home, disarmed, the payload
resting on the ground under it (--start air: airborne, armed, HOLD at
--altitude with the payload hanging at rest). The autopilot is PX4's
multicopter cascade with PX4's parameters (--autopilot thesis: the thesis's).

examples:
  slungload serve
  slungload serve --speed 4 --start air --altitude 5
  slungload serve --listen udpin://0.0.0.0:14560 --no-gcs --signing-key KEYFILE
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: the shipped Pelican, Table 3.1)")
    p.add_argument("--payload-mass", "--payload", dest="payload_mass", type=float, metavar="KG",
                   help="override the payload mass m^p [kg] (Table 3.1: 0.4)")
    p.add_argument("--cable-length", type=float, metavar="M", help="override the unstretched cable length l_1^0 [m]")
    p.add_argument("--listen", action="append", default=[], metavar="URL",
                   help="link the vehicle listens on (udpin://HOST:PORT, tcpin://HOST:PORT, serial://DEV:BAUD); "
                        "repeatable; replaces the default 14540 link")
    p.add_argument("--connect", action="append", default=[], metavar="URL",
                   help="link the vehicle sends to (udpout://HOST:PORT[?local_port=P], tcp://HOST:PORT); "
                        "repeatable; replaces the default 14540 link")
    p.add_argument("--gcs", default=None, metavar="URL",
                   help="ground-station link (default udpout://127.0.0.1:14550?local_port=18570)")
    p.add_argument("--no-gcs", action="store_true", help="no ground-station link")
    p.add_argument("--speed", type=float, default=1.0, metavar="X", help="run X times faster than real time")
    p.add_argument("--start", choices=("ground", "air"), default="ground",
                   help="boot on the ground, disarmed (default, like PX4 SITL) or airborne, armed, HOLD at --altitude")
    p.add_argument("--altitude", type=float, default=10.0, metavar="M", help="start altitude above home with --start air [m]")
    p.add_argument("--ready-delay-s", type=float, default=None, metavar="S",
                   help="boot time before the vehicle can arm, like PX4 SITL's estimator and checks "
                        "(default 10 s; arming before is TEMPORARILY_REJECTED; 0: ready at once)")
    p.add_argument("--actuator-input", choices=("motors", "mixer", "refuse"), default="motors",
                   help="SET_ACTUATOR_CONTROL_TARGET group 0 (PX4 v1.13 personality): motors (controls[i] = motor i, "
                        "a passthrough mixer; default), mixer (PX4 v1.13's mixer input roll/pitch/yaw/thrust, mixed "
                        "by --mixer), refuse (a v1.13 build with lockstep: dropped with PX4's text)")
    p.add_argument("--mixer", choices=("quad_w", "quad_x"), default="quad_w",
                   help="PX4 v1.13 multirotor mixer of --actuator-input mixer (default quad_w, v1.13 SITL's iris)")
    p.add_argument("--autopilot", choices=("px4", "thesis"), default="px4",
                   help="emulated autopilot cascade: PX4's multicopter controllers (default) or the thesis's (Table 3.2)")
    p.add_argument("--rate-hz", type=float, default=100.0, metavar="HZ", help="autopilot/physics tick rate [Hz]")
    p.add_argument("--rate", dest="rate_hz", type=float, help=argparse.SUPPRESS)   # old spelling, still accepted
    p.add_argument("--baud", type=int, default=57600, metavar="BAUD",
                   help="baud rate of a serial device given without one (/dev/ttyACM0) (default: %(default)s)")
    p.add_argument("--signing-key", metavar="KEY", help="MAVLink 2 signing key: 64 hex digits or a key file")
    p.add_argument("--camera-rate", type=float, default=50.0, metavar="HZ", help="payload camera frame rate")
    p.add_argument("--camera-noise", type=float, default=0.0, metavar="STD", help="camera noise, std of tan(theta)")
    p.add_argument("--camera-dropout", type=float, default=0.0, metavar="P", help="camera frame dropout probability")
    p.add_argument("--seed", type=int, default=0, help="seed of the camera noise/dropouts")
    p.add_argument("--camera-stream", type=int, default=None, metavar="PORT",
                   help="also serve the rendered camera (marker on the payload) as MJPEG on "
                        "http://127.0.0.1:PORT/stream.mjpg (0: any free port); see docs/camera.md")
    p.add_argument("--camera-file", metavar="TOML", help="camera file of the rendered camera "
                   "(default: companion/data/camera.toml; `slungload calibrate camera` writes one)")
    p.add_argument("--swing", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("VX", "VY", "VZ"),
                   help="initial payload velocity relative to the quadrotor [m/s] (swing disturbance)")
    p.add_argument("--velocity", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("VX", "VY", "VZ"),
                   help="initial quadrotor velocity [m/s] (NED; thesis Sim 2 starts at 6 0 0)")
    p.add_argument("--start-on-offboard", action="store_true",
                   help="boot hovering at rest and apply --velocity/--swing when OFFBOARD is first entered "
                        "(at a camera frame): a companion then flies a thesis scenario from its initial state")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="start value of a vehicle parameter (e.g. COM_OF_LOSS_T=0.5); repeatable")
    p.add_argument("--gains", metavar="FILE", help="controller gains TOML of the emulated autopilot (Table 3.2)")
    p.add_argument("--tlog", metavar="PATH", help="write a tlog of the first link (listed for log download)")
    p.add_argument("--log-dir", metavar="DIR",
                   help="offer the *.ulg / *.tlog files of DIR for log download (LOG_REQUEST_LIST), as PX4 its log/")
    p.add_argument("--status-interval", type=float, default=1.0, metavar="S",
                   help="print a status line every S wall-clock seconds (0: never)")


def _parse_params(items: list[str]) -> dict[str, float]:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--param {item!r}: expected NAME=VALUE")
        try:
            out[name.strip().upper()] = float(value)
        except ValueError:
            raise ValueError(f"--param {item!r}: {value!r} is not a number") from None
    return out


def build(args) -> tuple["object", "object"]:
    """(VehicleParams, VehicleConfig) from the parsed arguments (raises ValueError on bad input)."""
    from companion.mavlink.transport import parse_signing_key, parse_url
    from companion.params import VehicleParams
    from sim_bridge.vehicle.vehicle import DEFAULT_GCS_URL, DEFAULT_OFFBOARD_URL, PX4_READY_DELAY_S, VehicleConfig

    vehicle = VehicleParams.from_toml(args.vehicle)
    if args.payload_mass is not None:
        if not args.payload_mass > 0:
            raise ValueError("--payload-mass must be > 0")
        vehicle = vehicle.replace(payload_mass_kg=float(args.payload_mass))
    if args.cable_length is not None:
        if not args.cable_length > 0:
            raise ValueError("--cable-length must be > 0")
        vehicle = vehicle.with_cable(0, unstretched_length_m=float(args.cable_length))
    links = []
    for url in [*args.listen, *args.connect] or [DEFAULT_OFFBOARD_URL]:
        a = parse_url(url, baud=getattr(args, "baud", 57600))   # MAVSDK or pymavlink spelling
        if url in args.listen and a.scheme not in ("udpin", "tcpin", "serial"):
            raise ValueError(f"--listen {url}: use udpin://, tcpin:// or serial:// (or udpin:, tcpin:, a device)")
        if url in args.connect and a.scheme not in ("udpout", "tcp"):
            raise ValueError(f"--connect {url}: use udpout:// or tcp:// (or udpout:, tcp:)")
        links.append(str(a) if a.scheme == "serial" else url)
    if not args.no_gcs:
        gcs = args.gcs or DEFAULT_GCS_URL
        parse_url(gcs)
        links.append(gcs)
    key = parse_signing_key(args.signing_key) if args.signing_key else None
    config = VehicleConfig(
        links=tuple(links), altitude_m=args.altitude, speed=args.speed, rate_hz=args.rate_hz, signing_key=key,
        camera_rate_hz=args.camera_rate, camera_noise_std_tan=args.camera_noise,
        camera_dropout_probability=args.camera_dropout, camera_seed=args.seed,
        payload_relative_velocity_m_s=tuple(float(v) for v in args.swing),
        quad_velocity_m_s=tuple(float(v) for v in args.velocity), initial_state_on_offboard=args.start_on_offboard,
        params=_parse_params(args.param), gains_path=args.gains, tlog_path=args.tlog, log_dir=args.log_dir,
        start=args.start, autopilot=args.autopilot,
        ready_delay_s=PX4_READY_DELAY_S if args.ready_delay_s is None else args.ready_delay_s,
        actuator_input=args.actuator_input, px4_mixer=args.mixer)
    return vehicle, config


def run(args) -> int:
    import asyncio
    import signal
    import sys

    try:
        vehicle_params, config = build(args)
        from sim_bridge.vehicle.vehicle import SimVehicle
        vehicle = SimVehicle(vehicle_params, config)
        camera_config = None
        if args.camera_stream is not None:
            from companion.vision.camera_model import CameraConfig
            camera_config = CameraConfig.from_toml(args.camera_file)
    except ValueError as exc:
        print(f"slungload serve: {exc}", file=sys.stderr)
        return 2

    async def main() -> int:
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, stop.set)
            except (NotImplementedError, RuntimeError):
                pass
        try:
            await vehicle.start()
        except OSError as exc:
            print(f"slungload serve: cannot open link: {exc}", file=sys.stderr)
            return 1
        server = None
        if camera_config is not None:
            from sim_bridge.camera.stream import MjpegServer, attach_image_camera
            server = MjpegServer(port=args.camera_stream, jpeg_quality=camera_config.sensor.jpeg_quality)
            try:
                await server.start()
            except OSError as exc:
                print(f"slungload serve: cannot serve the camera on port {args.camera_stream}: {exc}", file=sys.stderr)
                await vehicle.stop()
                return 1
            attach_image_camera(vehicle, camera_config, server, seed=args.seed, threaded=True)
            print(f"  camera: {server.url} (MJPEG, X-Vehicle-Time-Us stamps)", flush=True)
        signing = " (MAVLink 2 signing on)" if config.signing_key else ""
        print(f"slungload vehicle: system {config.system_id} component {config.component_id}, "
              f"PX4-like quadrotor with a {vehicle_params.payload_mass_kg:g} kg slung payload, "
              + (f"HOLD at {config.altitude_m:g} m" if config.start == "air" else "on the ground, disarmed")
              + f", {config.autopilot} autopilot, speed x{config.speed:g}{signing}", flush=True)
        for url, link in zip(config.links, vehicle.links):
            local = link.local_address          # the bound address (a port-0 link shows the port it got)
            print(f"  link: {url}" + (f" [local {local[0]}:{local[1]}]" if local else ""), flush=True)
        if not (args.listen or args.connect):
            print("  connect a client with udpin://0.0.0.0:14540 (MAVSDK's default)", flush=True)
        print("  Ctrl-C stops.", flush=True)
        try:
            while not stop.is_set():
                try:
                    await asyncio.wait_for(stop.wait(), args.status_interval if args.status_interval > 0 else None)
                except asyncio.TimeoutError:
                    print(vehicle.status_line(), flush=True)
        finally:
            await vehicle.stop()
            if server is not None:
                await server.stop()
            print(f"stopped at t={vehicle.time_s:.2f} s", flush=True)
        return 0

    try:
        return asyncio.run(main())
    except KeyboardInterrupt:
        return 130
