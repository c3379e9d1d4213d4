"""The ``slungload`` command: one entry point, one subcommand per job.

Each subcommand lives in its own module, which exposes ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int`` and keeps its top-level
imports light, so that ``slungload --help`` stays fast. This file only
composes them; sim_bridge and tools are imported lazily, when their command runs.
"""
from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand -> module implementing it
COMMANDS: dict[str, str] = {
    "sim": "sim_bridge.scenario_cmd",
    "hitl": "companion.mavlink.hitl_cmd",
    "fly": "companion.mavlink.fly_cmd",
    "serve": "sim_bridge.serve_cmd",
    "reproduce": "tools.reproduce",
    "bench": "tools.bench",
    "calibrate": "calibration.cli",
    "sweep": "sim_bridge.sweep_cmd",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slungload",
        description=(
            "Input-shaped trajectories and swing-aware control for a quadrotor "
            "carrying a cable-suspended payload (Fielding 2019). "
            "Frames are NED, units SI. Run 'slungload COMMAND --help' for details."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, modname in COMMANDS.items():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name and modname.startswith(exc.name):
                continue  # command not built in this checkout
            raise
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
