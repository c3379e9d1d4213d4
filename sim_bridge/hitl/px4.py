"""``slungload hitl --autopilot px4-sitl[=LAUNCHER]``: the companion flies a real PX4 SITL whose simulator is px4-sim.

Three programs, as a user with PX4 would run them (docs/px4_sim.md's recipe in one command):
``slungload px4-sim --speed max --pace-companion`` (the slung-load plant, lockstep with PX4 and paced by the
companion's SYSTEM_TIME reports: docs/px4_sim.md), PX4 SITL on a free instance N
(:mod:`sim_bridge.px4_sim.sitl_runner`: the launcher given, else ``$SLUNGLOAD_PX4_SITL``, else
``../shared/px4-sitl/px4-sitl``), and ``slungload fly SCHEDULE --connect udpin://0.0.0.0:14540+N
--payload-link ... --arm --land --clock vehicle`` (the companion, its own process). PX4 boots on the
ground: the companion waits until PX4 is ready, arms, takes off, flies the schedule, lands and
disarms. The report is ``hitl``'s (the same metrics lines, ``metrics.json``, ``history.csv`` in the
output folder), plus where PX4's console and ULog are. The exit code is ``fly``'s.

A scenario (``sim1`` ... ``sim6`` or a scenario TOML) gives its schedule (written as
``schedule.toml`` in the output folder), vehicle file and gains; its initial state (a velocity, a
swing) cannot be given to a PX4 that boots on the ground, and is said so. Flown from the hover, the
schedule of a scenario that ends moving (Sims 2, 3, 5, 6) is brought to rest by ``fly``'s shaped stop at
its end (``companion.mavlink.flight_stop``) before LAND; ``fly``'s exit is not 0 if the vehicle is handed
back moving (``companion.metrics.handback_problem``).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

#: the ``--autopilot`` value that selects this path
AUTOPILOT = "px4-sitl"


def parse_autopilot(text: str | None) -> tuple[str, str | None]:
    """``("sim", None)``, ``("px4-sitl", None)`` or ``("px4-sitl", LAUNCHER)`` from ``--autopilot``."""
    if text in (None, "", "sim"):
        return "sim", None
    kind, _, launcher = text.partition("=")
    if kind != AUTOPILOT:
        raise ValueError(f"--autopilot {text!r}: expected 'sim' or '{AUTOPILOT}[=LAUNCHER]'")
    if _ and not launcher:
        raise ValueError(f"--autopilot {text!r}: give the launcher after '=' or leave '=' out")
    return AUTOPILOT, launcher or None


def write_schedule(scenario, path: Path) -> Path:
    """The scenario's schedule (shaper, maneuvers, limits) as a schedule TOML that ``fly`` reads."""
    import tomlkit

    sd = scenario.schedule.to_dict() if scenario.schedule is not None else {}
    if not sd.get("maneuver"):
        raise ValueError(f"{scenario.name}: no maneuvers to fly (a hold-only scenario needs the in-process vehicle)")
    doc = tomlkit.document()
    doc["name"] = scenario.name
    doc["description"] = f"schedule of scenario {scenario.name} ({scenario.source})"
    for key, value in sd.items():
        if key == "maneuver":
            aot = tomlkit.aot()
            for m in value:
                t = tomlkit.table()
                t.update(m)
                aot.append(t)
            doc["maneuver"] = aot
        else:
            doc[key] = value
    path.write_text(tomlkit.dumps(doc))
    return path


def fly_command(run, schedule: Path, out: Path, *, controller: str, output: str, vehicle: str | None,
                gains: str | None, force: bool, quiet: bool, no_plots: bool, stop: str = "shaped") -> list[str]:
    """The ``slungload fly`` command line for ``run`` (a started :class:`~sim_bridge.px4_sim.sitl_runner.Px4SitlRun`)."""
    cmd = [sys.executable, "-m", "companion.cli", "fly", str(schedule), "--connect", run.offboard_url,
           "--payload-link", run.payload_link_url, "--output", output, "--controller", controller,
           "--arm", "--land", "--clock", "vehicle", "--log", str(out), "--stop", stop]
    if vehicle:
        cmd += ["--vehicle", vehicle]
    if gains:
        cmd += ["--gains", gains]
    for flag, on in (("--force", force), ("--quiet", quiet), ("--no-plots", no_plots)):
        if on:
            cmd.append(flag)
    return cmd


def run_px4_sitl(args, scenario, is_schedule: bool, out: Path, launcher: str | None, say=print) -> tuple[int, dict]:
    """Fly ``scenario`` through PX4 SITL + px4-sim + ``fly``; returns (fly's exit code, its metrics)."""
    from sim_bridge.px4_sim.sitl_runner import Px4SitlError, Px4SitlRun, find_launcher

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = find_launcher(launcher)
    if path is None:
        raise ValueError("no PX4 SITL launcher: give --autopilot px4-sitl=LAUNCHER or set $SLUNGLOAD_PX4_SITL")
    if is_schedule:
        schedule = Path(args.target)
    else:
        schedule = write_schedule(scenario, out / "schedule.toml")
        if any(abs(float(v)) > 0 for v in (*scenario.quad_velocity_m_s, *scenario.payload_relative_velocity_m_s)):
            say(f"slungload hitl: note: {scenario.name}'s initial state (quad velocity "
                f"{list(scenario.quad_velocity_m_s)} m/s, payload {list(scenario.payload_relative_velocity_m_s)} m/s) "
                "is not applied: PX4 boots on the ground, the schedule is flown from a hover after takeoff")
    run = Px4SitlRun(out / "px4-sitl", launcher=path, vehicle=scenario.vehicle_file, speed=str(args.speed))
    try:
        try:
            run.start()
        except Px4SitlError as exc:
            raise ValueError(f"PX4 SITL did not start: {exc}") from None
        say(f"slungload hitl: PX4 SITL instance {run.instance} ready after {run.ready_wall_s:.1f} s "
            f"(console {run.console_path}); companion: fly {schedule} --connect {run.offboard_url}")
        cmd = fly_command(run, schedule, out, controller=args.controller, output=args.output,
                          vehicle=scenario.vehicle_file, gains=scenario.gains_file, force=args.force,
                          quiet=args.quiet, no_plots=args.no_plots, stop=getattr(args, "stop", "shaped"))
        code = run.run_companion(cmd).returncode        # PX4 held until fly is built and talks
    finally:
        run.stop()
    try:
        metrics = json.loads((out / "metrics.json").read_text())
    except (OSError, ValueError):
        metrics = {}
    metrics["px4_console"] = str(run.console_path)
    metrics["px4_ulog"] = [str(p) for p in run.ulog_paths()]
    metrics["px4_sitl_instance"] = run.claim.instance if run.claim else None
    metrics["px4_sitl_version"] = run.version
    if (out / "metrics.json").exists():            # fly's metrics plus where PX4's own records are
        from companion.flightlog import write_json
        write_json(out / "metrics.json", metrics)
    return code, metrics
