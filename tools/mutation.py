"""Mutation testing of the core math: plant small plausible bugs, one at a time, and see which tests notice.

``python -m tools.mutation [MODULE ...] [--max-per-module N] [--budget-s S] [--seed K] [--out DIR]
[--survivors-of DIR/mutation.json]``

For each module (default: the core list below) every mutable site is found in
its syntax tree, a seeded sample of at most ``--max-per-module`` sites is taken,
and for each the module's source is rewritten with that one change inside a
private copy of the checkout; the module's own tests (``MODULE_TESTS``) then
run there (``pytest -x -q``, with a timeout of three times their clean run).
A mutant is *killed* when the tests fail (or time out), *survived* when they
pass. Operators, each a bug a person could type:

* arithmetic: ``+`` <-> ``-``, ``*`` <-> ``/``, ``**`` -> ``*``
* comparison: ``<`` <-> ``<=``, ``>`` <-> ``>=``, ``==`` <-> ``!=``
* sign: ``-x`` -> ``x``
* constant: a float ``c`` -> ``1.05 c`` (0.0 -> 0.05), an int ``n`` -> ``n + 1`` (not in indices or ranges)

Docstrings, ``__repr__``/``__str__`` and error-message f-strings are left alone.
The report (``DIR/mutation.json`` and ``DIR/mutation.md``) gives the score per
module, ``killed / (killed + survived)``, and every survivor with its line, so a
person can kill it with a test or argue it equivalent. The checkout is never
modified. Exit 0 when the run completed (the score is a figure, not a verdict).
"""
from __future__ import annotations

import argparse
import ast
import json
import random
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: module -> the tests that are its own (the issue's "fail at least one test of their own module")
MODULE_TESTS: dict[str, tuple[str, ...]] = {
    "companion/shaping.py": ("tests/test_shaping.py", "tests/test_shaping_si.py"),
    "companion/trajectory.py": ("tests/test_trajectory.py",),
    "companion/pendulum.py": ("tests/test_pendulum.py",),
    "companion/control/swing_prediction.py": ("tests/test_control_swing_prediction.py",),
    "companion/control/oscillation.py": ("tests/test_control_oscillation.py",),
    "companion/control/position.py": ("tests/test_control_position.py", "tests/test_control_geometric.py"),
    "companion/control/attitude.py": ("tests/test_control_attitude.py",),
    "companion/control/flatness.py": ("tests/test_control_flatness.py",),
    "companion/control/allocation.py": ("tests/test_control_allocation.py",),
    "companion/control/geometric.py": ("tests/test_control_geometric.py", "tests/test_golden_closed_loop.py"),
    "companion/control/hold_compensation.py": ("tests/test_hold_compensation.py",),
    "companion/control/gains.py": ("tests/test_control_gains.py", "tests/test_gains_sampled.py"),
    "companion/estimation/camera.py": ("tests/test_estimation.py",),
    "companion/estimation/swing_frequency.py": ("tests/test_swing_frequency.py",),
    "sim_bridge/plant.py": ("tests/test_plant.py", "tests/test_ground.py"),
    "calibration/fits.py": ("tests/test_calibration_fits.py",),
}

_ARITH = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.Pow: ast.Mult}
_COMPARE = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
            ast.NotEq: ast.Eq}
_SYMBOL = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**", ast.Lt: "<",
           ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}


@dataclass(frozen=True)
class Site:
    """One mutation: where, what it was, what it becomes."""

    module: str
    line: int
    col: int
    operator: str
    original: str
    mutant: str


@dataclass
class Outcome:
    site: Site
    status: str          # killed | survived | timeout | error
    seconds: float


def _skipped_nodes(tree: ast.AST) -> set[int]:
    """ids of nodes inside docstrings, f-strings, repr/str methods, subscripts' index parts and range() calls."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.name in ("__repr__", "__str__"):
            skip.update(id(n) for n in ast.walk(node))
        if isinstance(node, ast.JoinedStr):
            skip.update(id(n) for n in ast.walk(node))
        if isinstance(node, ast.Subscript):
            skip.update(id(n) for n in ast.walk(node.slice))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("range", "print"):
            skip.update(id(n) for n in ast.walk(node))
        if isinstance(node, ast.Raise):
            skip.update(id(n) for n in ast.walk(node))
    return skip


def find_sites(module: str, source: str) -> list[Site]:
    """Every mutable site of a module's source, in source order."""
    tree = ast.parse(source)
    skip = _skipped_nodes(tree)
    sites: list[Site] = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.BinOp) and type(node.op) in _ARITH:
            sites.append(Site(module, node.lineno, node.col_offset, "arithmetic", _SYMBOL[type(node.op)],
                              _SYMBOL[_ARITH[type(node.op)]]))
        elif isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _COMPARE:
            op = type(node.ops[0])
            sites.append(Site(module, node.lineno, node.col_offset, "comparison", _SYMBOL[op], _SYMBOL[_COMPARE[op]]))
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            sites.append(Site(module, node.lineno, node.col_offset, "sign", "-x", "x"))
        elif isinstance(node, ast.Constant) and type(node.value) in (int, float):
            v = node.value
            new = (v * 1.05 if v != 0.0 else 0.05) if isinstance(v, float) else v + 1
            sites.append(Site(module, node.lineno, node.col_offset, "constant", repr(v), repr(new)))
    return sorted(sites, key=lambda s: (s.line, s.col, s.operator))


class _Mutator(ast.NodeTransformer):
    def __init__(self, site: Site):
        self.site = site
        self.done = False

    def _here(self, node) -> bool:
        return (not self.done and getattr(node, "lineno", None) == self.site.line
                and getattr(node, "col_offset", None) == self.site.col)

    def visit_BinOp(self, node):
        self.generic_visit(node)
        if self.site.operator == "arithmetic" and self._here(node) and type(node.op) in _ARITH:
            node.op = _ARITH[type(node.op)]()
            self.done = True
        return node

    def visit_Compare(self, node):
        self.generic_visit(node)
        if self.site.operator == "comparison" and self._here(node):
            node.ops = [_COMPARE[type(node.ops[0])]()]
            self.done = True
        return node

    def visit_UnaryOp(self, node):
        self.generic_visit(node)
        if self.site.operator == "sign" and self._here(node) and isinstance(node.op, ast.USub):
            self.done = True
            return node.operand
        return node

    def visit_Constant(self, node):
        if self.site.operator == "constant" and self._here(node) and type(node.value) in (int, float):
            self.done = True
            return ast.copy_location(ast.Constant(value=ast.literal_eval(self.site.mutant)), node)
        return node


def mutate(source: str, site: Site) -> str:
    """The module's source with the one mutation applied (formatting is regenerated by ``ast.unparse``)."""
    tree = ast.parse(source)
    m = _Mutator(site)
    tree = m.visit(tree)
    if not m.done:
        raise ValueError(f"site not found: {site}")
    return ast.unparse(ast.fix_missing_locations(tree))


def _pytest(copy: Path, tests: tuple[str, ...], timeout_s: float) -> tuple[str, float]:
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-n", "0", "-p", "no:cacheprovider", "--no-header", *tests]
    try:
        proc = subprocess.run(cmd, cwd=copy, capture_output=True, text=True, timeout=timeout_s,
                              env={**_env(), "PYTHONDONTWRITEBYTECODE": "1", "NUMBA_CACHE_DIR": str(copy / ".numba")})
    except subprocess.TimeoutExpired:
        return "timeout", time.perf_counter() - t0
    dt = time.perf_counter() - t0
    if proc.returncode == 0:
        return "survived", dt
    if proc.returncode == 1:
        return "killed", dt
    return "error", dt   # collection/usage error: the mutant broke import (counted as killed in the score)


def _env() -> dict[str, str]:
    import os

    return dict(os.environ)


def _copy_checkout(dest: Path) -> None:
    ignore = shutil.ignore_patterns(".git", ".ci", "runs", "__pycache__", "*.egg-info", ".pytest_cache", "venv")
    for name in ("companion", "sim_bridge", "calibration", "tools", "tests", "pyproject.toml"):
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=ignore)
        elif src.exists():
            shutil.copy2(src, dest / name)


def survivors_of(report_json: str | Path) -> dict[str, list[Site]]:
    """module -> the surviving sites of an earlier run's ``mutation.json`` (to re-test after new tests)."""
    data = json.loads(Path(report_json).read_text())
    return {mod: [Site(**s) for s in d["survivors"]] for mod, d in data["modules"].items()}


def run(modules: list[str], max_per_module: int, budget_s: float, seed: int,
        progress=None, only: dict[str, list[Site]] | None = None) -> list[Outcome]:
    """Mutate, test and classify; stops starting new mutants when ``budget_s`` is spent.

    ``only``: module -> sites to test instead of a fresh sample (e.g. :func:`survivors_of`)."""
    outcomes: list[Outcome] = []
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="slungload-mutation-") as tmp:
        copy = Path(tmp)
        _copy_checkout(copy)
        for module in modules:
            tests = MODULE_TESTS.get(module)
            if not tests:
                raise ValueError(f"{module}: no tests mapped in tools.mutation.MODULE_TESTS")
            path = copy / module
            original = path.read_text()
            status, clean_s = _pytest(copy, tests, timeout_s=max(600.0, budget_s))
            if status != "survived":
                raise RuntimeError(f"{module}: its tests fail before any mutation ({status}); fix them first")
            sites = find_sites(module, original)
            rng = random.Random(f"{seed}:{module}")   # per module: a module's sample does not depend on the list
            if only is not None:
                known = set(sites)
                sample = [s for s in only.get(module, []) if s in known]
                if len(sample) != len(only.get(module, [])):
                    raise ValueError(f"{module}: some listed sites no longer exist (the source changed)")
            elif len(sites) <= max_per_module:
                sample = sites
            else:
                sample = sorted(rng.sample(sites, max_per_module), key=lambda s: (s.line, s.col))
            for site in sample:
                if time.perf_counter() - t_start > budget_s:
                    break
                try:
                    path.write_text(mutate(original, site))
                    status, dt = _pytest(copy, tests, timeout_s=3.0 * clean_s + 10.0)
                finally:
                    path.write_text(original)
                outcomes.append(Outcome(site, status, dt))
                if progress:
                    progress(outcomes[-1], len(outcomes))
    return outcomes


def summarise(outcomes: list[Outcome]) -> dict[str, dict]:
    per: dict[str, dict] = {}
    for o in outcomes:
        d = per.setdefault(o.site.module, {"killed": 0, "survived": 0, "timeout": 0, "error": 0, "survivors": []})
        d[o.status] += 1
        if o.status == "survived":
            d["survivors"].append(asdict(o.site))
    for d in per.values():
        dead = d["killed"] + d["timeout"] + d["error"]
        total = dead + d["survived"]
        d["score"] = round(dead / total, 4) if total else None
    return per


def write_report(per: dict[str, dict], out: Path, meta: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "mutation.json").write_text(json.dumps({"meta": meta, "modules": per}, indent=1) + "\n")
    lines = ["| module | mutants | killed | survived | score |", "|---|---|---|---|---|"]
    for mod, d in per.items():
        n = d["killed"] + d["survived"] + d["timeout"] + d["error"]
        score = "-" if d["score"] is None else f"{100 * d['score']:.0f} %"
        lines.append(f"| `{mod}` | {n} | {n - d['survived']} | {d['survived']} | {score} |")
    lines += ["", "Survivors:", ""]
    for mod, d in per.items():
        for s in d["survivors"]:
            lines.append(f"- `{mod}:{s['line']}:{s['col']}` {s['operator']}: `{s['original']}` -> `{s['mutant']}`")
    (out / "mutation.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.mutation", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("modules", nargs="*", help=f"modules to mutate (default: all {len(MODULE_TESTS)} core modules)")
    ap.add_argument("--max-per-module", type=int, default=30, help="mutants sampled per module (default %(default)s)")
    ap.add_argument("--budget-s", type=float, default=3600.0, help="wall-time budget [s] (default %(default)s)")
    ap.add_argument("--seed", type=int, default=1, help="sampling seed (default %(default)s)")
    ap.add_argument("--out", default="runs/mutation", help="report folder (default %(default)s)")
    ap.add_argument("--survivors-of", metavar="JSON", help="re-test only the survivors listed in an earlier "
                    "mutation.json (after adding tests); modules default to those it lists")
    args = ap.parse_args(argv)
    only = None
    if args.survivors_of:
        try:
            only = survivors_of(args.survivors_of)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"mutation: {args.survivors_of}: cannot read survivors: {exc}", file=sys.stderr)
            return 2
    modules = args.modules or (list(only) if only is not None else list(MODULE_TESTS))
    unknown = [m for m in modules if m not in MODULE_TESTS]
    if unknown:
        print(f"mutation: unknown module(s) {unknown}; known: {', '.join(MODULE_TESTS)}", file=sys.stderr)
        return 2
    if args.max_per_module < 1 or not args.budget_s > 0:
        print("mutation: --max-per-module must be >= 1 and --budget-s > 0", file=sys.stderr)
        return 2

    def progress(o: Outcome, n: int) -> None:
        print(f"[{n}] {o.site.module}:{o.site.line} {o.site.operator} {o.site.original} -> {o.site.mutant}: "
              f"{o.status} ({o.seconds:.1f} s)", file=sys.stderr)

    t0 = time.perf_counter()
    outcomes = run(modules, args.max_per_module, args.budget_s, args.seed, progress, only=only)
    per = summarise(outcomes)
    write_report(per, Path(args.out), {"seed": args.seed, "max_per_module": args.max_per_module,
                                       "wall_s": round(time.perf_counter() - t0, 1)})
    print((Path(args.out) / "mutation.md").read_text())
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
