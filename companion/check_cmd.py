"""``slungload check SCHEDULE.toml [--vehicle F]``: the pre-flight check, without flying.

Plans every maneuver from its nominal start state, in order, and checks it for thrust and
body-rate feasibility and against the envelope (``companion.preflight``); prints one line per
failing maneuver and plots the planned trajectory. Exit 0 when the schedule passes, 2 when
it does not (or the file is bad): the same check ``fly`` and ``hitl`` run before OFFBOARD.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "check a maneuver schedule before flight (feasibility and envelope) and plot the planned trajectory"
#: the highest start hover ``--altitude`` takes [m]
MAX_ALTITUDE_M = 10000.0

DESCRIPTION = __doc__ + """
A schedule whose last maneuver ends moving (a velocity or acceleration other than zero) is
refused: the vehicle would be handed back at speed (companion.schedule.end_motion_problem).
The envelope's PX4 limits (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN, MPC_TILTMAX_AIR) are PX4's
defaults here, unless given with --param NAME=VALUE (fly and hitl read them from the vehicle).
A schedule's [limits] table may tighten any limit (docs/schedule.md).
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("schedule", help="maneuver schedule TOML")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: the shipped Pelican, Table 3.1)")
    p.add_argument("--altitude", type=float, default=10.0, metavar="M",
                   help="height of the start hover above the ground [m] (default: %(default)s, the simulated "
                        "vehicle's start)")
    p.add_argument("--hold-s", type=float, default=2.0,
                   help="hold after the last maneuver, checked as well [s] (default: %(default)s, as fly)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a PX4 parameter value to use instead of PX4's default (repeatable)")
    p.add_argument("--out", metavar="DIR", help="where the plot goes (default: runs/check-SCHEDULE)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plot")


def _params(items) -> dict[str, float]:
    from companion.envelope import PX4_PARAMS
    out = {}
    for it in items:
        name, sep, value = str(it).partition("=")
        name = name.strip().upper()
        if not sep or name not in PX4_PARAMS:
            raise ValueError(f"--param: expected NAME=VALUE with NAME one of {', '.join(PX4_PARAMS)}, got {it!r}")
        try:
            out[name] = float(value)
        except ValueError:
            raise ValueError(f"--param {name}: expected a number, got {value!r}") from None
    return out


def prepare(schedule_path, vehicle, px4_params=None):
    """Load ``schedule_path`` (one loader: ``companion.schedule.load_schedule``) and its envelope.

    Returns ``(schedule, envelope)``; raises ``ValueError`` (one line naming the file) for a bad
    file or a ``[limits]`` value looser than the default.
    """
    from companion.envelope import Envelope
    from companion.schedule import load_schedule

    schedule = load_schedule(schedule_path, period_s=vehicle.swing_period_s, g=vehicle.gravity_m_s2)
    envelope = Envelope.from_vehicle(vehicle, px4_params).tightened(schedule.limits_dict, schedule.source)
    return schedule, envelope


def run(args: argparse.Namespace) -> int:
    import math
    import warnings

    from companion.exitcodes import ExitCode
    from companion.params import VehicleParams
    from companion.preflight import check_schedule
    from companion.schedule import MAX_HOLD_S, end_motion_problem

    try:
        if not (math.isfinite(args.altitude) and math.isfinite(args.hold_s) and args.hold_s >= 0):
            raise ValueError("--altitude and --hold-s must be finite (--hold-s >= 0)")
        if args.hold_s > MAX_HOLD_S or abs(args.altitude) > MAX_ALTITUDE_M:
            raise ValueError(f"--hold-s at most {MAX_HOLD_S:g} s and --altitude within {MAX_ALTITUDE_M:g} m "
                             f"(got {args.hold_s:g} s, {args.altitude:g} m)")
        vehicle = VehicleParams.from_toml(args.vehicle)
        schedule, envelope = prepare(args.schedule, vehicle, _params(args.param))
        moving = end_motion_problem(schedule, shaped_stop=bool(getattr(args, "shaped_stop", False)))
        if moving:
            raise ValueError(moving)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            report = check_schedule(schedule, envelope, period_s=vehicle.swing_period_s, g=vehicle.gravity_m_s2,
                                    start_position=(0.0, 0.0, -float(args.altitude)),
                                    end_s=schedule.end_time_s + float(args.hold_s))
    except ValueError as exc:
        print(f"slungload check: {exc}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    seen = set()
    for w in caught:
        msg = str(w.message)
        if msg not in seen and issubclass(w.category, UserWarning) and schedule.source in msg:
            seen.add(msg)
            print(f"warning: {msg}", file=sys.stderr)
    for line in report.lines():
        print(line)
    print(report.summary())
    if not args.no_plots:
        out = Path(args.out) if args.out else Path("runs") / f"check-{Path(args.schedule).stem}"
        path = plot_planned(report, envelope, out / "planned_trajectory.png", title=schedule.name or schedule.source)
        print(f"planned trajectory: {path}", file=sys.stderr)
    return int(ExitCode.OK if report.ok else ExitCode.BAD_INPUT)


def plot_planned(report, envelope, path, title: str = ""):
    """Top view, speeds and heights of the planned reference, with the limits and the violations."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    p = report.planned
    t, pos, vel = p["t_s"], p["position"], p["velocity"]
    fig, axes = plt.subplots(1, 3, figsize=(14.0, 4.2), dpi=100)
    ax = axes[0]
    ax.plot(pos[:, 1], pos[:, 0], color="tab:green", label="planned")
    ax.plot(pos[0, 1], pos[0, 0], "ko", label="start")
    ax.set_xlabel("east y [m]")
    ax.set_ylabel("north x [m]")
    ax.set_title("top view")
    ax.axis("equal")
    ax = axes[1]
    ax.plot(t, np.hypot(vel[:, 0], vel[:, 1]), label="horizontal speed")
    ax.plot(t, -vel[:, 2], label="climb speed")
    ax.axhline(envelope.max_horizontal_speed_m_s, color="tab:blue", ls="--", lw=0.8, label="max horizontal")
    ax.axhline(envelope.max_climb_speed_m_s, color="tab:orange", ls="--", lw=0.8, label="max climb")
    ax.axhline(-envelope.max_descent_speed_m_s, color="tab:orange", ls=":", lw=0.8, label="max descent")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("[m/s]")
    ax.set_title("speed")
    ax = axes[2]
    h = -pos[:, 2]
    ax.plot(t, h, label="quadrotor")
    ax.plot(t, h - envelope.payload_below_quad_m, label="payload (hanging)")
    ax.axhline(envelope.min_quad_height_m, color="tab:blue", ls="--", lw=0.8, label="min quadrotor")
    ax.axhline(envelope.min_payload_height_m, color="tab:orange", ls="--", lw=0.8, label="min payload")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("height above ground [m]")
    ax.set_title("height")
    for i, v in enumerate(report.violations):
        for a in axes[1:]:
            a.axvline(v.t_s, color="red", lw=0.6, alpha=0.6, label="check failed" if i == 0 else None)
    for a in axes:
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize=7)
    fig.suptitle(f"{title}: {'passes' if report.ok else 'FAILS'} the pre-flight check")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
