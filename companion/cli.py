"""The ``slungload`` command: one entry point, one subcommand per job, registered by each package.

Each subcommand lives in its own module, which exposes ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int`` and keeps its top-level
imports light, so that ``slungload --help`` stays fast. Packages register their
commands as entry points in ``pyproject.toml``::

    [project.entry-points."slungload.commands"]
    sim = "sim_bridge.sim.command"

(one line per command: NAME = "MODULE"), so this module composes them without
knowing them: companion does not depend on sim_bridge, calibration or tools.
Installed entry points are read from the package metadata (``pip install -e .``
refreshes them); run from a source checkout (``python -m companion.cli``), the
checkout's own ``pyproject.toml`` is read as well and wins, so a command added
there works before reinstalling.
"""
from __future__ import annotations

import argparse
import importlib
import sys
import tomllib
from importlib import metadata
from pathlib import Path

#: the entry-point group of slungload subcommands
GROUP = "slungload.commands"


def _checkout_commands() -> dict[str, str]:
    """NAME -> MODULE from the ``pyproject.toml`` of the source checkout holding this package, if any."""
    path = Path(__file__).resolve().parent.parent / "pyproject.toml"
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError):
        return {}
    if data.get("project", {}).get("name") != "slungload":
        return {}
    eps = data["project"].get("entry-points", {}).get(GROUP, {})
    return {str(k): str(v) for k, v in eps.items()}


def commands() -> dict[str, str]:
    """Every registered subcommand: NAME -> MODULE (installed entry points, then the checkout's)."""
    found = {ep.name: ep.value for ep in metadata.entry_points(group=GROUP)}
    found.update(_checkout_commands())
    return dict(sorted(found.items()))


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
    for name, modname in commands().items():
        modname = modname.split(":", 1)[0]
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name and modname.startswith(exc.name):
                continue  # registered, but its package is not in this installation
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
