"""``slungload bench``: speed figures of the product, measured, never asserted.

Benchmarks live in ``tools/bench_*.py``; each exposes ``run(quick: bool) ->
list[dict]`` whose rows have ``name``, ``value``, ``unit`` and optionally
``note``. This module discovers them, runs them one after another on one core
and prints a table (and ``--json FILE`` for machines).
"""
from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
import time

HELP = "run the speed benchmarks (trajectory, plant, controllers, MPC, control-loop jitter)"


def available() -> list[str]:
    import tools
    return sorted(m.name[len("bench_"):] for m in pkgutil.iter_modules(tools.__path__)
                  if m.name.startswith("bench_"))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--only", action="append", metavar="NAME",
                   help="run only this benchmark (repeatable); choices: " + ", ".join(available()))
    p.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON")


def run(args: argparse.Namespace) -> int:
    names = args.only or available()
    unknown = sorted(set(names) - set(available()))
    if unknown:
        print(f"slungload bench: unknown benchmark(s): {', '.join(unknown)}", file=sys.stderr)
        return 2
    rows: list[dict] = []
    for name in names:
        t0 = time.perf_counter()
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        mod = importlib.import_module(f"tools.bench_{name}")
        for row in mod.run(quick=args.quick):
            row = {"bench": name, **row}
            rows.append(row)
            note = f"  ({row['note']})" if row.get("note") else ""
            print(f"{row['name']:<58} {row['value']:>12.4g} {row['unit']}{note}", flush=True)
        print(f"[bench] {name} done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return 0
