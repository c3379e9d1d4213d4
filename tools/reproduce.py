"""``slungload reproduce TARGET --out DIR``: regenerate the thesis's figures and tables.

Each target lives in its own module exposing ``run(args) -> int``; this file
only dispatches. Targets write PNG figures, CSV/Markdown tables and a flat
``metrics.json`` into ``--out``.
"""
from __future__ import annotations

import argparse
import importlib

HELP = "reproduce the thesis's figures and tables (ch2, table3.3, table3.4, ch4)"
DESCRIPTION = """Reproduce thesis results and write them to --out.

targets:
  ch2        Figs. 2.3, 2.4, 2.7-2.11 and residual-swing metrics (gantry model)
  table3.3   cable-length sweep of sec. 3.4.4 (Controllers A and C)
  table3.4   payload-mass sweep of sec. 3.4.4 (Controllers A and C)
  ch4        Sims 4-6 with Controllers C, D, E (sec. 4.3)
"""

#: target -> module providing run(args)
TARGETS: dict[str, str] = {
    "ch2": "tools.reproduce_ch2",
    "table3.3": "tools.reproduce_tables",
    "table3.4": "tools.reproduce_tables",
    "ch4": "tools.reproduce_ch4",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("target", choices=sorted(TARGETS), help="what to reproduce")
    p.add_argument("--out", metavar="DIR", help="output directory (default: runs/reproduce-TARGET, numbered "
                   "-2, -3, ... instead of overwriting an earlier run)")
    p.add_argument("--jobs", type=int, default=None,
                   help="worker processes for sweeps (default: number of cores)")
    p.add_argument("--no-plots", action="store_true", help="skip PNG figures")
    p.add_argument("--rate-hz", type=float, default=None,
                   help="controller rate for the ch. 3 table sweeps (default: the module's; "
                        "the thesis evaluated its control law continuously inside ode15s)")


def run(args: argparse.Namespace) -> int:
    if not args.out:
        from companion.run_dir import default_run_dir
        args.out = str(default_run_dir("reproduce", args.target))
    mod = importlib.import_module(TARGETS[args.target])
    return int(mod.run(args) or 0)
