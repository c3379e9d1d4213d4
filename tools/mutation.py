"""Mutation testing of the core math: plant small plausible bugs, one at a time, and see which tests notice.

``python -m tools.mutation [MODULE ... | all] [--operators all|field] [--max-per-module N] [--budget-s S]
[--seed K] [--out DIR] [--survivors-of DIR/mutation.json] [--list]``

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

and the bugs this field makes (``--operators field`` runs only these):

* axis: a constant index ``v[0]`` <-> ``v[1]``, ``v[2]`` <-> ``v[3]`` (x/y, roll/pitch, q_y/q_z), ``v[1]`` -> ``v[2]``
  on vectors of three (y/z)
* unit: a float constant scaled by 100 (cm/m, Pa/hPa), 1000 (ms/s, mm/m) or 180/pi (rad/deg);
  ``radians`` <-> ``degrees``
* minmax: ``min`` <-> ``max``, ``np.minimum`` <-> ``np.maximum``, ``np.fmin`` <-> ``np.fmax``
* factor: a product loses a factor that is a constant or a name such as ``g``, ``pi``, ``two_pi``
  (``a * b`` -> ``a``): the missing ``g``, ``2 pi``, ``1/2``
* frame: ``R @ v`` -> ``R.T @ v`` (body vs NED: the rotation used the wrong way round)
* boolean: ``and`` <-> ``or``, ``not x`` -> ``x``

Docstrings, ``__repr__``/``__str__`` and error-message f-strings are left alone.
The report (``DIR/mutation.json`` and ``DIR/mutation.md``) gives the score per
module, ``killed / (killed + survived)``, and every survivor with its line, so a
person can kill it with a test or argue it equivalent. The checkout is never
modified. Exit 0 when the run completed (the score is a figure, not a verdict).
"""
from __future__ import annotations

import argparse
import ast
import functools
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

#: module -> the tests that are its own (each planted bug must "fail at least one test of its own module")
MODULE_TESTS: dict[str, tuple[str, ...]] = {
    "companion/shaping.py": ("tests/unit/companion/test_shaping.py", "tests/unit/companion/test_shaping_si.py"),
    "companion/trajectory.py": ("tests/unit/companion/test_trajectory.py",),
    "companion/pendulum.py": ("tests/unit/companion/test_pendulum.py",),
    "companion/control/swing_prediction.py": ("tests/unit/companion/test_control_swing_prediction.py",),
    "companion/control/oscillation.py": ("tests/unit/companion/test_control_oscillation.py",),
    "companion/control/position.py": ("tests/unit/companion/test_control_position.py", "tests/unit/companion/test_control_geometric.py"),
    "companion/control/attitude.py": ("tests/unit/companion/test_control_attitude.py",),
    "companion/control/flatness.py": ("tests/unit/companion/test_control_flatness.py",),
    "companion/control/allocation.py": ("tests/unit/companion/test_control_allocation.py",),
    "companion/control/geometric.py": ("tests/unit/companion/test_control_geometric.py", "tests/integration/test_golden_closed_loop.py"),
    "companion/control/hold_compensation.py": ("tests/unit/companion/test_hold_compensation.py",),
    "companion/control/gains.py": ("tests/unit/companion/test_control_gains.py", "tests/unit/companion/test_gains_sampled.py"),
    "companion/estimation/camera.py": ("tests/unit/companion/test_estimation.py",),
    "companion/estimation/swing_frequency.py": ("tests/unit/companion/test_swing_frequency.py",),
    "companion/estimation/geometry.py": ("tests/unit/companion/test_estimation_geometry.py",
                                         "tests/unit/companion/test_estimation.py"),
    "companion/estimation/kalman.py": ("tests/unit/companion/test_estimation_geometry.py",
                                       "tests/unit/companion/test_estimation.py"),
    # not test_camera_stream.py (HTTP streaming, slow) nor test_honest_clocks.py (only the dataclass)
    "companion/vision/marker.py": ("tests/unit/companion/test_marker.py", "tests/unit/companion/test_vision.py"),
    "sim_bridge/plant/dynamics.py": ("tests/unit/sim_bridge/test_plant.py", "tests/unit/sim_bridge/test_ground.py"),
    "sim_bridge/vehicle/autopilot/braking.py": ("tests/unit/sim_bridge/test_hold_braking.py",),
    # the emulated PX4 cascade: its stage tests first (fast, per axis), then the cascade's own (vehicle runs)
    "sim_bridge/vehicle/autopilot/px4_position.py": ("tests/unit/sim_bridge/test_px4_cascade_stages.py", "tests/unit/sim_bridge/test_px4_cascade.py"),
    "sim_bridge/vehicle/autopilot/px4_attitude.py": ("tests/unit/sim_bridge/test_px4_cascade_stages.py", "tests/unit/sim_bridge/test_px4_cascade.py"),
    "sim_bridge/vehicle/autopilot/px4_rate.py": ("tests/unit/sim_bridge/test_px4_cascade_stages.py", "tests/unit/sim_bridge/test_px4_cascade.py"),
    "sim_bridge/vehicle/autopilot/smoothing.py": ("tests/unit/sim_bridge/test_px4_cascade_stages.py", "tests/unit/sim_bridge/test_px4_cascade.py"),
    "calibration/fits.py": ("tests/unit/calibration/test_calibration_fits.py",),
    "companion/envelope.py": ("tests/unit/companion/test_envelope.py", "tests/unit/companion/test_envelope_bounds.py"),
    "companion/mavlink/output_mapping.py": ("tests/unit/companion/test_vehicle_output_mapping.py",
                                            "tests/unit/sim_bridge/test_vehicle_actuator_personality.py"),
    # modules whose own tests run them as commands or through their package
    "sim_bridge/sweep/run.py": ("tests/integration/test_sweep_dask.py", "tests/integration/test_sweep_resume.py"),
    "sim_bridge/sweep/command.py": ("tests/integration/test_sweep_dask.py", "tests/integration/test_sweep_resume.py", "tests/integration/test_lean_install.py"),
    "sim_bridge/sweep/report.py": ("tests/integration/test_sweep_dask.py",),
    "companion/check_cmd.py": ("tests/unit/companion/test_check.py",),
    "sim_bridge/px4_sim/command.py": ("tests/interop/test_px4_sim_cli.py",),
    # the derived mapping pulls in tests/integration/test_sweep_resume.py (whole sweeps); the spec's own unit tests
    "sim_bridge/sweep/spec.py": ("tests/unit/sim_bridge/test_sweep_spec.py", "tests/unit/sim_bridge/test_sweep_spec_reader.py"),
}

#: tests too slow to run once per mutant (whole closed-loop flights, real clients); a module whose only
#: importers are these needs an entry in MODULE_TESTS
_SLOW_TESTS = ("test_hitl", "test_fly", "test_mavsdk", "test_mavproxy", "test_real_px4", "test_docs_commands",
               "test_soak", "test_sweep_dask", "test_reproduce", "test_camera_hitl", "test_adaptive_hitl",
               "test_serve_fly", "test_safety_flight", "test_differential", "test_lean_install", "test_camera_fly",
               "test_shaped_stop_real_px4", "test_shaped_stop_flight", "test_hitl_px4", "test_analyze",
               "test_outcome_campaign")


def mutable_modules() -> list[str]:
    """Every module of companion/, sim_bridge/ and calibration/ that has code to mutate (tools/ aside)."""
    mods = []
    for pkg in ("companion", "sim_bridge", "calibration"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if path.name != "__init__.py" and "__pycache__" not in rel:
                mods.append(rel)
    return mods


def module_tests(module: str) -> tuple[str, ...]:
    """A module's own tests: MODULE_TESTS where listed, else the fast test files that import it by name."""
    if module in MODULE_TESTS:
        return MODULE_TESTS[module]
    dotted = module[:-3].replace("/", ".")
    direct = tuple(test for test, names in _test_imports().items() if dotted in names)
    if direct:
        return direct
    # no test imports it by name: the fast tests of the modules that import it, up to two steps up the
    # import graph (a package's __init__ counts as a module, so its re-exports are followed)
    graph = _module_imports()
    users: set[str] = {dotted}
    for _ in range(2):
        users |= {m for m, names in graph.items() if names & users}
    users.discard(dotted)
    return tuple(test for test, names in _test_imports().items() if names & users)


def _imported_names(tree: ast.AST, package: str = "") -> frozenset[str]:
    """Absolute names a module imports (relative imports resolved against ``package``)."""
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parent = ".".join(parts[:len(parts) - node.level + 1])
                base = f"{parent}.{base}" if base else parent
            if base:
                names.add(base)
                names.update(f"{base}.{a.name}" for a in node.names)
    return frozenset(names)


@functools.lru_cache(maxsize=1)
def _module_imports() -> dict[str, frozenset[str]]:
    """dotted module name -> the names it imports, for every module of the three packages."""
    out = {}
    for pkg in ("companion", "sim_bridge", "calibration"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()[:-3]
            if path.name == "__init__.py":      # a package re-exports its modules: importers of it use them
                dotted = rel[: -len("/__init__")].replace("/", ".")
                package = dotted
            else:
                dotted = rel.replace("/", ".")
                package = dotted.rsplit(".", 1)[0]
            out[dotted] = _imported_names(ast.parse(path.read_text()), package)
    return out


@functools.lru_cache(maxsize=1)
def _test_imports() -> dict[str, frozenset[str]]:
    """test file -> the module names it imports (``from a.b import c`` counts as a.b and a.b.c)."""
    out = {}
    for test in sorted((ROOT / "tests").rglob("test_*.py")):
        if any(test.name.startswith(s) for s in _SLOW_TESTS):
            continue
        try:
            tree = ast.parse(test.read_text())
        except SyntaxError:
            continue
        out[test.relative_to(ROOT).as_posix()] = _imported_names(tree)
    return out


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


#: operators that imitate the bugs of this field (axes, units, limits, factors, frames, logic)
FIELD_OPERATORS = ("axis", "unit", "minmax", "factor", "frame", "boolean")
_AXIS_SWAP = {0: 1, 1: 0, 2: 3, 3: 2}
_UNIT_SCALES = (100.0, 1000.0, 180.0 / 3.141592653589793)
_MINMAX = {"min": "max", "max": "min", "minimum": "maximum", "maximum": "minimum", "fmin": "fmax", "fmax": "fmin",
           "radians": "degrees", "degrees": "radians", "deg2rad": "rad2deg", "rad2deg": "deg2rad"}
_FACTOR_NAMES = {"g", "gg", "g_m_s2", "gravity_m_s2", "GRAVITY_M_S2", "pi", "two_pi", "tau", "half"}


def _call_name(node: ast.Call) -> str | None:
    f = node.func
    return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None


def _is_factor(node: ast.expr) -> bool:
    if isinstance(node, ast.Constant) and type(node.value) in (int, float) and node.value not in (0, 1, -1):
        return True
    name = node.id if isinstance(node, ast.Name) else node.attr if isinstance(node, ast.Attribute) else None
    return name in _FACTOR_NAMES


def _axis_sites(module: str, tree: ast.AST) -> list[Site]:
    """Constant indices of subscripts (``v[0]``, ``q[2]``, ``a[:, 1]``): swapped with the neighbouring axis."""
    sites = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Subscript):
            continue
        parts = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
        for part in parts:
            if isinstance(part, ast.Constant) and type(part.value) is int and part.value in _AXIS_SWAP:
                sites.append(Site(module, part.lineno, part.col_offset, "axis", repr(part.value),
                                  repr(_AXIS_SWAP[part.value])))
    return sites


def _field_sites(module: str, node: ast.AST) -> list[Site]:
    sites = []
    at = (module, getattr(node, "lineno", 0), getattr(node, "col_offset", 0))
    if isinstance(node, ast.Constant) and type(node.value) is float and node.value not in (0.0, 1.0):
        for k, scale in enumerate(_UNIT_SCALES):
            sites.append(Site(*at, "unit", repr(node.value), repr(node.value * scale) + f"#{k}"))
    elif isinstance(node, ast.Call) and _call_name(node) in _MINMAX:
        name = _call_name(node)
        sites.append(Site(*at, "unit" if "rad" in name or "deg" in name else "minmax", name, _MINMAX[name]))
    elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mult):
        if _is_factor(node.left):
            sites.append(Site(*at, "factor", ast.unparse(node), ast.unparse(node.right)))
        if _is_factor(node.right):
            sites.append(Site(*at, "factor", ast.unparse(node), ast.unparse(node.left)))
    elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
        sites.append(Site(*at, "frame", ast.unparse(node.left), ast.unparse(node.left) + ".T"))
    elif isinstance(node, ast.BoolOp):
        sites.append(Site(*at, "boolean", type(node.op).__name__.lower(),
                          "or" if isinstance(node.op, ast.And) else "and"))
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
        sites.append(Site(*at, "boolean", "not x", "x"))
    return sites


def find_sites(module: str, source: str, operators: tuple[str, ...] | None = None) -> list[Site]:
    """Every mutable site of a module's source, in source order (``operators``: only these kinds)."""
    tree = ast.parse(source)
    skip = _skipped_nodes(tree)
    sites: list[Site] = [s for s in _axis_sites(module, tree)]
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        sites.extend(_field_sites(module, node))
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
    if operators is not None:
        sites = [s for s in sites if s.operator in operators]
    return sorted(sites, key=lambda s: (s.line, s.col, s.operator, s.mutant))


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
        elif (self.site.operator == "factor" and self._here(node) and isinstance(node.op, ast.Mult)
              and ast.unparse(node) == self.site.original):
            self.done = True
            keep = node.right if ast.unparse(node.right) == self.site.mutant else node.left
            return keep
        elif (self.site.operator == "frame" and self._here(node) and isinstance(node.op, ast.MatMult)
              and ast.unparse(node.left) == self.site.original):
            node.left = ast.copy_location(ast.Attribute(value=node.left, attr="T", ctx=ast.Load()), node.left)
            self.done = True
        return node

    def visit_Subscript(self, node):
        self.generic_visit(node)
        if self.site.operator != "axis" or self.done:
            return node
        parts = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
        for part in parts:
            if (isinstance(part, ast.Constant) and part.lineno == self.site.line
                    and part.col_offset == self.site.col and type(part.value) is int):
                part.value = int(self.site.mutant)
                self.done = True
        return node

    def visit_Call(self, node):
        self.generic_visit(node)
        if self.site.operator in ("minmax", "unit") and self._here(node) and _call_name(node) == self.site.original:
            if isinstance(node.func, ast.Name):
                node.func.id = self.site.mutant
            else:
                node.func.attr = self.site.mutant
            self.done = True
        return node

    def visit_BoolOp(self, node):
        self.generic_visit(node)
        if self.site.operator == "boolean" and self._here(node):
            node.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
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
        if self.site.operator == "boolean" and self._here(node) and isinstance(node.op, ast.Not):
            self.done = True
            return node.operand
        return node

    def visit_Constant(self, node):
        if self.site.operator in ("constant", "unit") and self._here(node) and type(node.value) in (int, float):
            self.done = True
            value = ast.literal_eval(self.site.mutant.split("#")[0])
            return ast.copy_location(ast.Constant(value=value), node)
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
                              env={**_env(), "PYTHONDONTWRITEBYTECODE": "1", "NUMBA_CACHE_DIR": str(copy / ".numba"),
                                   # one process, one module's tests: tests/conftest.py's warm-up of every numba
                                   # kernel (7 s a mutant at load, 16 s in a cold copy) buys nothing here; a test
                                   # that needs a kernel compiles it into the copy's cache once
                                   "SLUNGLOAD_WARM_KERNELS": "0"})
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
        progress=None, only: dict[str, list[Site]] | None = None,
        operators: tuple[str, ...] | None = None) -> list[Outcome]:
    """Mutate, test and classify; stops starting new mutants when ``budget_s`` is spent.

    ``only``: module -> sites to test instead of a fresh sample (e.g. :func:`survivors_of`);
    ``operators``: sample only these kinds of mutation (e.g. :data:`FIELD_OPERATORS`)."""
    outcomes: list[Outcome] = []
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="slungload-mutation-") as tmp:
        copy = Path(tmp)
        _copy_checkout(copy)
        for module in modules:
            tests = module_tests(module)
            if not tests:
                raise ValueError(f"{module}: no fast test imports it; map its tests in tools.mutation.MODULE_TESTS")
            path = copy / module
            original = path.read_text()
            status, clean_s = _pytest(copy, tests, timeout_s=max(600.0, budget_s))
            if status != "survived":
                raise RuntimeError(f"{module}: its tests fail before any mutation ({status}); fix them first")
            sites = find_sites(module, original, operators)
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
    ap.add_argument("modules", nargs="*", help=f"modules to mutate (default: the {len(MODULE_TESTS)} core modules; "
                    "'all': every module of companion/, sim_bridge/, calibration/)")
    ap.add_argument("--operators", choices=("all", "field"), default="all",
                    help="'field': only the bugs of this field (axis, unit, minmax, factor, frame, boolean)")
    ap.add_argument("--list", action="store_true", help="print each module with the tests it is run against, and exit")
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
    if modules == ["all"]:
        modules = mutable_modules()
    unknown = [m for m in modules if m not in MODULE_TESTS and m not in mutable_modules()]
    if unknown:
        print(f"mutation: unknown module(s) {unknown}; give paths such as companion/frames.py, or 'all'",
              file=sys.stderr)
        return 2
    if args.list:
        for m in modules:
            print(f"{m}: {' '.join(module_tests(m)) or '(no fast test imports it)'}")
        return 0
    if args.max_per_module < 1 or not args.budget_s > 0:
        print("mutation: --max-per-module must be >= 1 and --budget-s > 0", file=sys.stderr)
        return 2

    def progress(o: Outcome, n: int) -> None:
        print(f"[{n}] {o.site.module}:{o.site.line} {o.site.operator} {o.site.original} -> {o.site.mutant}: "
              f"{o.status} ({o.seconds:.1f} s)", file=sys.stderr)

    t0 = time.perf_counter()
    operators = FIELD_OPERATORS if args.operators == "field" else None
    outcomes = run(modules, args.max_per_module, args.budget_s, args.seed, progress, only=only, operators=operators)
    per = summarise(outcomes)
    write_report(per, Path(args.out), {"seed": args.seed, "max_per_module": args.max_per_module,
                                       "wall_s": round(time.perf_counter() - t0, 1)})
    print((Path(args.out) / "mutation.md").read_text())
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
