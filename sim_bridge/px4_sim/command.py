"""``slungload px4-sim``: the slung-load plant as PX4's external simulator (SITL over TCP 4560, HITL over serial)."""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from typing import Any

#: the status line's period (wall time)
STATUS_PERIOD_S = 1.0

HELP = "the slung-load plant as a PX4 simulator: HIL_SENSOR/HIL_GPS to PX4, HIL_ACTUATOR_CONTROLS back (lockstep)"
DESCRIPTION = """\
Be the external simulator of a real PX4: PX4 SITL connects to TCP 4560 as the
simulator_mavlink client (a SITL target that waits for an external simulator,
e.g. `make px4_sitl none_iris`), or a flight controller in HITL mode talks over
USB serial. The vehicle boots on the ground at home (PX4's default SITL home,
Zurich, 488 m) with the payload lying below it; PX4 arms, takes off (the payload
lifts once the cable is taut) and lands. Sensors at 250 Hz in lockstep with PX4
over TCP; in real time over serial.

The payload camera (LANDING_TARGET angles, stamped in PX4's clock) goes to the
companion on a second link, not through PX4:
  slungload fly SCHEDULE.toml --connect udpin://0.0.0.0:14540 --payload-link udpin://0.0.0.0:14541

--export-params FILE.params writes the PX4 parameters matching the vehicle file
(QGroundControl format) and exits, only those the target has: --target sitl
(default with --listen) or hitl (default with --serial), --px4-version 1.17
(control allocation, CA_*) or 1.13 (mixer files; adds COM_RC_IN_MODE 4 and
COM_RCL_EXCEPT 7 for a companion-only setup). The target also decides how
PX4's motor outputs become pulses: 1000-2000 us in SITL (PX4 SITL's simulated
PWM), the vehicle file's [esc] range in HITL. See docs/px4_sim.md.

--pace-companion: companion-paced lockstep. `fly --clock vehicle` reports each finished control tick
on the payload link (SYSTEM_TIME, time_boot_ms = that tick's vehicle time); once it has, physics (and
PX4, which waits for each HIL_SENSOR) runs at most --companion-lead-s of vehicle time ahead of it, so a
companion short of CPU slows the world instead of falling behind it. A companion silent for
--companion-timeout-s wall seconds (not started yet, finished) releases the pace. The status line and
the summary count the waits ("paced"). Not with --serial (HITL keeps its own clock) or PX4 without lockstep.

Values that do not fit their MAVLink field (a vehicle out of control: HIL_STATE_QUATERNION's
int16 vz ends at 327.67 m/s) are saturated and counted ("saturated" in the status line).

exit codes: 0 done (--duration-s reached, --export-params written, Ctrl-C), 1 the
connection task failed (the reason is printed), 2 bad input or a link that cannot be opened.

examples:
  slungload px4-sim
  slungload px4-sim --speed max --tlog sim.tlog
  slungload px4-sim --serial /dev/ttyACM0:921600
  slungload px4-sim --export-params pelican.params
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: the shipped Pelican, Table 3.1)")
    p.add_argument("--listen", default="tcpin://0.0.0.0:4560", metavar="tcpin://HOST:PORT",
                   help="where PX4 SITL connects (default: %(default)s; PX4 uses 4560 + instance)")
    p.add_argument("--serial", metavar="DEV:BAUD", help="HITL: talk to a flight controller on this serial port "
                   "instead (real time, no lockstep), e.g. /dev/ttyACM0:921600")
    p.add_argument("--payload-link", default="udpout://127.0.0.1:14541", metavar="URL",
                   help="link to the companion for the payload camera (default: %(default)s; 'none': off)")
    p.add_argument("--speed", default="1", metavar="X|max",
                   help="at most X times real time, or 'max': as fast as PX4 answers (default: %(default)s)")
    p.add_argument("--rate-hz", type=float, default=250.0, help="HIL_SENSOR rate [Hz] (default: %(default)s)")
    p.add_argument("--home", metavar="LAT,LON,ALT",
                   help="home (deg, deg, m AMSL; default PX4's SITL home 47.397742,8.545594,488)")
    p.add_argument("--mag-field", metavar="DECL,INCL,GAUSS",
                   help="Earth field at home: declination [deg], inclination [deg], strength [gauss] "
                        "(default: 3.0,63.5,0.483, PX4's default home)")
    p.add_argument("--seed", type=int, default=0, help="seed of all sensor and camera noise (default: %(default)s)")
    p.add_argument("--no-noise", action="store_true", help="perfect sensors (no noise or bias)")
    p.add_argument("--camera-rate", type=float, default=50.0, metavar="HZ", help="payload camera frame rate")
    p.add_argument("--camera-noise", type=float, default=0.0, metavar="STD", help="camera noise, std of tan(theta)")
    p.add_argument("--duration-s", type=float, metavar="S", help="stop after S simulated seconds")
    p.add_argument("--tlog", metavar="PATH", help="tlog of the simulator link (both directions)")
    p.add_argument("--truth-csv", metavar="PATH",
                   help="write the true quadrotor and payload positions and swing angle every 10 ms of PX4's clock "
                        "(evaluation: fly on PX4 sees only estimates; sim_bridge/px4_sim/truth.py)")
    p.add_argument("--export-params", metavar="FILE.params",
                   help="write the PX4 parameters matching the vehicle file (QGroundControl format) and exit")
    p.add_argument("--target", choices=("sitl", "hitl"),
                   help="the PX4 served: sitl (default; its PWM is always 1000-2000 us) or hitl (default with "
                        "--serial; outputs scale to the vehicle file's [esc] range); decides --export-params' set")
    p.add_argument("--px4-version", choices=("1.17", "1.13"), default="1.17",
                   help="PX4 version for --export-params: 1.17 (control allocation) or 1.13 (mixers) "
                        "(default: %(default)s)")
    p.add_argument("--pace-companion", action="store_true",
                   help="companion-paced lockstep: wait for fly's SYSTEM_TIME progress reports on the payload link "
                        "(see above)")
    p.add_argument("--companion-lead-s", type=float, default=None, metavar="S",
                   help="with --pace-companion: how far physics may run ahead of the companion's last finished "
                        "tick [s of vehicle time] (default: 0.03, three 100 Hz ticks)")
    p.add_argument("--companion-timeout-s", type=float, default=None, metavar="S",
                   help="with --pace-companion: wall seconds of companion silence after which physics runs "
                        "unpaced (default: 1.0)")
    p.add_argument("--quiet", action="store_true", help="no status lines")


def _floats(text: str, n: int, option: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        vals = tuple(float(v) for v in parts)
    except ValueError:
        vals = ()
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{option} {text!r}: expected {n} comma-separated finite numbers")
    return vals


def build(args):
    """(vehicle, Px4SimConfig, speed or None) from the arguments; ValueError on bad input."""
    from companion.geo import GeoReference
    from companion.mavlink.transport import parse_url
    from companion.params import VehicleParams
    from sim_bridge.px4_sim.hil_sensors import HilSensorConfig
    from sim_bridge.px4_sim.simulator import Px4SimConfig

    vehicle = VehicleParams.from_toml(args.vehicle)
    if args.speed == "max":
        speed = None
    else:
        try:
            speed = float(args.speed)
        except ValueError:
            speed = math.nan
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"--speed {args.speed!r}: expected a number > 0 or 'max'")
    listen = parse_url(args.listen)
    if listen.scheme != "tcpin":
        raise ValueError(f"--listen {args.listen}: PX4 SITL is a TCP client, use tcpin://HOST:PORT")
    if args.serial:
        parse_url("serial://" + args.serial)
    if args.payload_link != "none":
        parse_url(args.payload_link)
    sensor_kw = {"sensor_rate_hz": args.rate_hz, "noise": not args.no_noise}
    if args.home:
        lat, lon, alt = _floats(args.home, 3, "--home")
        sensor_kw["home"] = GeoReference(lat, lon, alt)
    if args.mag_field:
        d, i, f = _floats(args.mag_field, 3, "--mag-field")
        sensor_kw.update(mag_declination_deg=d, mag_inclination_deg=i, mag_strength_gauss=f)
    for name, v in (("--camera-rate", args.camera_rate), ("--camera-noise", args.camera_noise)):
        if not (math.isfinite(v) and v >= 0) or (name == "--camera-rate" and v <= 0):
            raise ValueError(f"{name} {v}: out of range")
    if args.duration_s is not None and not (math.isfinite(args.duration_s) and args.duration_s > 0):
        raise ValueError(f"--duration-s {args.duration_s}: expected a time > 0 [s]")
    pace = getattr(args, "pace_companion", False)
    lead, silence = getattr(args, "companion_lead_s", None), getattr(args, "companion_timeout_s", None)
    if not pace and (lead is not None or silence is not None):
        raise ValueError("--companion-lead-s/--companion-timeout-s: only with --pace-companion")
    if pace:
        if args.serial:
            raise ValueError("--pace-companion: not with --serial (HITL runs in real time on PX4's own clock)")
        if args.payload_link == "none":
            raise ValueError("--pace-companion: the companion reports on the payload link; --payload-link none has none")
        if lead is not None and not (math.isfinite(lead) and 0 <= lead < 10):
            raise ValueError(f"--companion-lead-s {lead}: expected a time in [0, 10) s")
        if silence is not None and not (math.isfinite(silence) and 0 < silence < 3600):
            raise ValueError(f"--companion-timeout-s {silence}: expected a time in (0, 3600) s")
    target = args.target or ("hitl" if args.serial else "sitl")
    config = Px4SimConfig(sensors=HilSensorConfig(**sensor_kw), seed=args.seed, camera_rate_hz=args.camera_rate,
                          camera_noise_std_tan=args.camera_noise, target=target)
    return vehicle, config, speed


def run(args: argparse.Namespace) -> int:
    import asyncio

    try:
        vehicle, config, speed = build(args)
        if args.export_params:
            from sim_bridge.px4_sim.params_file import write_qgc_params
            params = write_qgc_params(args.export_params, vehicle, source=args.vehicle or "the shipped Pelican",
                                      target=config.target, px4_version=args.px4_version)
            print(f"slungload px4-sim: wrote {len(params)} PX4 parameters for PX4 {args.px4_version} "
                  f"{config.target.upper()} to {args.export_params}", file=sys.stderr)
            return 0
    except (ValueError, OSError) as exc:
        print(f"slungload px4-sim: {exc}", file=sys.stderr)
        return 2
    try:
        return asyncio.run(_main(args, vehicle, config, speed))
    except KeyboardInterrupt:
        return 0


@dataclass(frozen=True)
class _Links:
    """The links ``_main`` opened: the payload link (or None) and either the HITL serial link or the SITL
    TCP server with its bound port."""

    payload: Any = None
    serial: Any = None
    server: Any = None
    port: int | None = None


def _say(args):
    """The status printer: stderr lines, or nothing with --quiet."""
    return (lambda *a: None) if args.quiet else (lambda text: print(text, file=sys.stderr, flush=True))


def _close_outputs(sim, payload) -> None:
    """Close what every ending closes: the payload link and the truth CSV."""
    if payload is not None:
        payload.close()
    if sim.truth is not None:
        sim.truth.close()


def _open_truth(sim, args) -> bool:
    """--truth-csv: the true positions' writer on ``sim``; False (message printed) if it cannot open."""
    if getattr(args, "truth_csv", None):
        from sim_bridge.px4_sim.truth import TruthCsv
        try:
            sim.truth = TruthCsv(args.truth_csv)
        except OSError as exc:
            print(f"slungload px4-sim: --truth-csv {args.truth_csv}: {exc.strerror or exc}", file=sys.stderr)
            return False
    return True


async def _open_links(args, sim, config, speed) -> _Links:
    """The payload link and the PX4 side (serial for HITL, else the listening TCP server); ValueError or
    OSError when one cannot open (the payload link, if it opened, is closed again)."""
    from companion.mavlink.transport import open_link

    payload = None
    if args.payload_link != "none":
        payload = await open_link(args.payload_link, source_system=config.system_id,
                                  source_component=100, queue_size=0)
    try:
        if args.serial:
            link = await open_link("serial://" + args.serial, source_system=config.system_id,
                                   source_component=config.component_id, tlog_path=args.tlog, queue_size=0)
            return _Links(payload=payload, serial=link)
        server = _sitl_server(args, sim, speed, payload)
        return _Links(payload=payload, server=server, port=await server.start())
    except (ValueError, OSError):
        if payload is not None:
            payload.close()
        raise


def _sitl_server(args, sim, speed, payload):
    """The TCP server PX4 SITL connects to (--listen), companion-paced with --pace-companion."""
    from companion.mavlink.transport import parse_url
    from sim_bridge.px4_sim.link import COMPANION_LEAD_S, COMPANION_TIMEOUT_S, Px4SimServer

    addr = parse_url(args.listen)
    pace = getattr(args, "pace_companion", False)
    lead = (args.companion_lead_s if args.companion_lead_s is not None else COMPANION_LEAD_S) if pace else None
    silence = getattr(args, "companion_timeout_s", None) or COMPANION_TIMEOUT_S
    return Px4SimServer(sim, addr.host, addr.port, speed=speed, payload_link=payload,
                        tlog_path=args.tlog, companion_lead_s=lead, companion_timeout_s=silence)


def _stop_on_signals(stop_run) -> None:
    """SIGINT/SIGTERM end the run normally (summary line, exit 0), e.g. from the real-PX4 runner's teardown."""
    import asyncio
    import signal

    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop_run)
        except (NotImplementedError, RuntimeError, ValueError):     # not the main thread (tests)
            pass


def _status_line(sim, server) -> str:
    """The once-a-second status line of a SITL run."""
    s = sim.state
    c = server.counters
    return (f"t={sim.plant.time_s:8.2f} s  {'connected' if server.connected else 'waiting  '} "
            f"{'armed' if sim.armed else 'disarmed'}  z={s.quad_position[2]:+7.2f} m  "
            f"payload z={s.payload_position[2]:+7.2f} m  "
            + (f"real time (PX4 without lockstep) {c['real_time_steps']} " if c["real_time_steps"]
               else f"lockstep {c['lockstep_steps']} ") +
            (f"paced {c['paced_waits']} ({server.paced_wait_s:.1f} s) " if server.companion_lead_s is not None
             else "") +
            f"bad {c['bad_data']} nonfinite {sim.counters['nonfinite_controls']} "
            f"saturated {sim.counters['saturated_values']}")


async def _run_hitl(args, sim, links: _Links, stop, say) -> int:
    """HITL: real time over the serial link until --duration-s or a signal; 1 if the link fails."""
    from sim_bridge.px4_sim.link import run_realtime

    say(f"slungload px4-sim: HITL on {args.serial} (real time); camera to {args.payload_link}")
    try:
        await run_realtime(sim, links.serial, links.payload, duration_s=args.duration_s, stop=stop)
    except Exception as exc:       # no traceback and no hang: the reason and exit 1
        print(f"slungload px4-sim: HITL link failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    finally:
        links.serial.close()
        _close_outputs(sim, links.payload)
    return 0


async def _run_sitl(args, sim, config, speed, links: _Links, say) -> int:
    """SITL: serve PX4 on the TCP server (status every second) until --duration-s, a signal or a failure."""
    import asyncio
    import time

    server = links.server
    say(f"slungload px4-sim: waiting for PX4 on tcp port {links.port} (lockstep, sensors {config.sensors.sensor_rate_hz:g} Hz, "
        f"speed {'max' if speed is None else f'{speed:g}x'}"
        + (f", paced by the companion, lead {server.companion_lead_s:g} s" if server.companion_lead_s is not None
           else "") + f"); camera to {args.payload_link}")

    async def status() -> None:
        while True:
            await asyncio.sleep(STATUS_PERIOD_S)
            say(_status_line(sim, server))

    task = None if args.quiet else asyncio.create_task(status())
    t0 = time.monotonic()
    try:
        await server.run(args.duration_s)
    finally:
        if task is not None:
            task.cancel()
        await server.close()
        _close_outputs(sim, links.payload)
    say(f"slungload px4-sim: {sim.plant.time_s:.2f} s simulated in {time.monotonic() - t0:.2f} s; "
        f"{server.counters}; {sim.counters}"
        + (f"; paced by the companion: {server.counters['paced_waits']} waits, {server.paced_wait_s:.2f} s"
           if server.companion_lead_s is not None else "") + (f"; saturated {sim.saturations}" if sim.saturations else ""))
    if server.failure is not None:
        print(f"slungload px4-sim: {server.failure}; stopped", file=sys.stderr, flush=True)
        return 1
    return 0


async def _main(args, vehicle, config, speed) -> int:
    import asyncio

    from sim_bridge.px4_sim.simulator import Px4Simulator

    sim = Px4Simulator(vehicle, config)
    if not _open_truth(sim, args):
        return 2
    try:
        links = await _open_links(args, sim, config, speed)
    except (ValueError, OSError) as exc:
        print(f"slungload px4-sim: cannot open link: {exc}", file=sys.stderr)
        _close_outputs(sim, None)
        return 2
    say = _say(args)
    stop = asyncio.Event()
    _stop_on_signals(stop.set if args.serial else links.server.stop)
    if args.serial:
        return await _run_hitl(args, sim, links, stop, say)
    return await _run_sitl(args, sim, config, speed, links, say)
