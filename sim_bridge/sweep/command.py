"""``slungload sweep SPEC.toml --out DIR [--workers N] [--scheduler tcp://HOST:PORT] [--resume]``.

Parameter sweeps and Monte Carlo runs of closed-loop simulations on Dask
(``sim_bridge/sweep/run.py``; spec format in ``sim_bridge/sweep/spec.py`` and docs/sweep.md).

Exit codes: 0 every case recorded (ok or unstable); 1 some cases raised (recorded with
status ``error``) or were lost with the scheduler (rerun with ``--resume``); 2 bad spec,
arguments or output directory (nothing written); 3 cluster unreachable, no workers, or
workers without the package; 130 interrupted (finished cases are kept; ``--resume``).
"""
from __future__ import annotations

import argparse
import signal
import sys

HELP = "run a parameter sweep / Monte Carlo of closed-loop simulations on a local or remote Dask cluster"
DESCRIPTION = HELP + """

SPEC is a sweep TOML file or a shipped spec (table3_3, table3_4: thesis Tables 3.3 and 3.4):

    name = "cable-vs-controller"
    base = "sim1"              # built-in scenario or scenario TOML path
    duration_s = 10.0          # optional
    [grid]                     # cartesian product; a bare value is one fixed value
    cable_length_m = [0.6, 1.0]
    controller = ["A", "C"]
    [random]                   # optional Monte Carlo draws on top of each grid point
    samples = 20
    seed = 1
    payload_mass_kg = { dist = "uniform", low = 0.3, high = 0.6 }

Writes DIR/results.parquet, DIR/results.csv (one row per case: parameters, status,
message, metrics.json keys), DIR/cases.jsonl (the journal --resume reads), and
DIR/report.md with PNG heatmaps and box plots. Axes and distributions: docs/sweep.md.
Exit codes: 0 all cases recorded, 1 some cases errored/timed out/lost, 2 bad input, 3 cluster, 130 interrupted.
Bounded before starting: at most --max-cases cases, none costlier than 5e7 steps; a case running longer
than 900 s of wall time is stopped and recorded with status "timeout".
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="sweep spec TOML (or table3_3, table3_4)")
    p.add_argument("--out", required=True, help="results directory (created; must not hold another sweep)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the embedded LocalCluster (default: one per core)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on an existing Dask cluster instead of an embedded one")
    p.add_argument("--resume", action="store_true", help="continue a sweep in DIR, skipping finished cases")
    p.add_argument("--dashboard-address", default="127.0.0.1:8787",
                   help="embedded cluster's dashboard (default 127.0.0.1:8787; another port if taken; 'none')")
    p.add_argument("--heatmap", action="append", metavar="X,Y", default=None,
                   help="draw a heatmap over grid axes X (columns) and Y (rows); repeatable "
                        "(default: the first 3 pairs of grid axes with several values)")
    p.add_argument("--no-report", action="store_true", help="skip report.md and the PNG figures")
    p.add_argument("--max-cases", type=int, default=None, metavar="N",
                   help="refuse a spec of more than N cases before expanding any (default: 100000); a case "
                        "costlier than 5e7 steps (duration x its highest rate) is refused as well")


#: what the ``[sweep]`` extra installs and this command imports (pyproject.toml)
SWEEP_EXTRA_MODULES = ("dask", "distributed", "pyarrow")


def missing_sweep_modules() -> list[str]:
    """The modules of the ``[sweep]`` extra that cannot be imported here (empty when installed)."""
    import importlib.util
    missing = []
    for m in SWEEP_EXTRA_MODULES:
        try:
            if importlib.util.find_spec(m) is None:
                missing.append(m)
        except (ImportError, ValueError):
            missing.append(m)
    return missing


def run(args: argparse.Namespace) -> int:
    def fail(msg: str, code: int = 2) -> int:
        print(f"slungload sweep: {msg}", file=sys.stderr)
        return code

    missing = missing_sweep_modules()
    if missing:
        return fail(f"needs the sweep extra ({', '.join(missing)} not installed): "
                    "python -m pip install 'slungload[sweep]' (from a checkout: python -m pip install -e '.[sweep]')")
    from sim_bridge.sweep.run import SweepError, run_sweep
    from sim_bridge.sweep.spec import load_spec

    if args.workers is not None and args.workers < 1:
        return fail(f"--workers: must be >= 1, got {args.workers}")
    if args.workers is not None and args.scheduler:
        return fail("--workers applies to the embedded cluster; with --scheduler the cluster's workers are used")
    if args.max_cases is not None and args.max_cases < 1:
        return fail(f"--max-cases: must be >= 1, got {args.max_cases}")
    if args.scheduler and "://" not in args.scheduler:
        return fail(f"--scheduler: expected tcp://HOST:PORT, got {args.scheduler!r}")
    try:
        spec = load_spec(args.spec, **({} if args.max_cases is None else {"max_cases": args.max_cases}))
    except ValueError as exc:
        return fail(str(exc))
    heatmaps = []
    for h in args.heatmap or ():
        pair = [a.strip() for a in h.split(",")]
        bad = [a for a in pair if a not in spec.grid]
        if len(pair) != 2 or bad or pair[0] == pair[1]:
            return fail(f"--heatmap {h}: expected two different [grid] axes X,Y of {spec.source} "
                        f"({', '.join(spec.grid) or 'none'})")
        heatmaps.append((pair[0], pair[1]))
    dash = None if str(args.dashboard_address).lower() == "none" else args.dashboard_address
    prev = signal.signal(signal.SIGTERM, _raise_interrupt)      # a terminated sweep ends like Ctrl-C
    try:
        res = run_sweep(spec, args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                        dashboard_address=dash, report=not args.no_report, heatmaps=heatmaps or None,
                        max_cases=args.max_cases)
    except SweepError as exc:
        return fail(str(exc), exc.code)
    except KeyboardInterrupt:
        print(f"slungload sweep: interrupted; finished cases are in {args.out} (continue with --resume)",
              file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, prev)
    c = res.counts
    rate = f", {res.sim_s / res.wall_s:.1f} simulated s per wall s" if res.ran and res.wall_s > 0 else ""
    print(f"[sweep] {spec.name}: {len(res.rows)}/{res.total} cases recorded ({res.skipped} resumed, {res.ran} run "
          f"in {res.wall_s:.1f} s{rate}): {c['ok']} ok, {c['unstable']} unstable, {c['error']} errors"
          + (f", {res.lost} lost (rerun with --resume)" if res.lost else ""), file=sys.stderr)
    print(f"wrote {args.out}/results.parquet, results.csv"
          + ("" if args.no_report else ", report.md"), file=sys.stderr)
    if c.get("timeout"):
        print(f"[sweep] {c['timeout']} case(s) stopped at the per-case time limit (status timeout)", file=sys.stderr)
    return 1 if (c["error"] or c.get("timeout") or res.lost) else 0


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt
