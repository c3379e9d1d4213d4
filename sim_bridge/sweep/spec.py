"""Sweep specifications: the spec TOML, its axes, and the cases it expands to (pure, no Dask here).

A sweep spec (``slungload sweep SPEC.toml``; format in docs/sweep.md)::

    name = "cable-vs-controller"
    base = "sim1"              # a built-in scenario or a scenario TOML path
    # duration_s = 10.0        # optional override of the base scenario
    [grid]                     # the cartesian product of these axes
    cable_length_m = [0.6, 1.0]
    controller = ["A", "C"]
    initial_swing_velocity_m_s = "sqrt(2 * g * cable_length_m)"   # a bare value: one fixed value
    [random]                   # optional Monte Carlo draws on top of each grid point
    samples = 0
    seed = 1
    # payload_mass_kg = { dist = "uniform", low = 0.3, high = 0.6 }

Every case is a pure function of its parameters: :func:`case_inputs` turns the
base scenario and one case's parameter dict into the arguments of
``sim_bridge.sim.scenario.simulate``; the measurement-noise seed is itself a
parameter (``noise_seed``, default the base scenario's). Random draws use
common random numbers: draw ``i`` of an axis has the same value at every grid
point (an independent ``numpy`` generator seeded with ``(seed, i, crc32(axis))``),
so grid points are compared on the same draws, and adding an axis leaves the
other axes' draws unchanged.

The case id is a stable hash of the base scenario's content, the duration and
the parameters (:func:`case_id`); ``--resume`` skips ids already recorded.
"""
from __future__ import annotations

import ast
import dataclasses
import hashlib
import itertools
import json
import math
import operator
import zlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from companion.config import Reader, load_toml
from companion.schedule import Schedule

#: bump when the meaning of a parameter changes, so old results are not resumed as new ones
CASE_HASH_VERSION = 1

_TOP = {"name", "base", "duration_s", "grid", "random"}
_CONTROLLERS = ("A", "B", "C", "D", "E")
_SHAPERS = ("none", "zv", "zvd", "zvdd", "zvddd", "ei", "2ei", "3ei")    # companion.schedule kinds
_PAYLOAD_SOURCES = ("direct", "camera")
#: named rules for ``initial_swing_velocity_m_s`` (an expression of the same variables)
SWING_VELOCITY_RULES = {
    # Table 3.3 (sec. 3.4.4): 0.5 v^2 = g l0, the kinetic energy that lifts the payload to the horizontal
    "swing_to_horizontal": "sqrt(2 * g * cable_length_m)",
}


@dataclass(frozen=True)
class Axis:
    """One sweep parameter: its type, its admissible values and what it means."""

    name: str
    kind: str                      # "float", "int", "bool", "choice"
    doc: str
    low: float | None = None       # bound (inclusive unless low_open)
    low_open: bool = False
    high: float | None = None
    choices: tuple[str, ...] = ()
    expression: bool = False       # a string is an expression of the case's vehicle (initial swing)

    def check(self, r: Reader, section: str | None, key: str) -> Any:
        """The value at ``[section] key`` of ``r`` converted to this axis's type; ValueError
        ``FILE: [section] key: message`` (:meth:`companion.config.Reader.error`) otherwise."""
        v = r.raw(section, key)
        if self.kind == "choice":
            match = [c for c in self.choices if isinstance(v, str) and c.lower() == v.strip().lower()]
            if not match:
                raise r.error(section, key, f"expected one of {', '.join(self.choices)}, got {v!r}")
            return match[0]
        if self.kind == "bool":
            return r.boolean(section, key)
        if self.expression and isinstance(v, str):
            try:
                _check_expression(SWING_VELOCITY_RULES.get(v.strip(), v))
            except ValueError as exc:
                raise r.error(section, key, str(exc)) from None
            return v.strip()
        if self.kind == "int":
            r.integer(section, key)
        else:
            r.number(section, key)
        if self.low is not None and (v <= self.low if self.low_open else v < self.low):
            raise r.error(section, key, f"must be {'>' if self.low_open else '>='} {self.low:g}, got {v}")
        if self.high is not None and v > self.high:
            raise r.error(section, key, f"must be <= {self.high:g}, got {v}")
        return int(v) if self.kind == "int" else float(v)

    def check_value(self, source: str, section: str | None, key: str, v: Any) -> Any:
        """:meth:`check` of a value that is not itself a key of the file (a list element, a draw, a
        distribution's bound), reported at ``FILE: [section] key``."""
        return self.check(_reader_at(source, section, key, v), section, key)


def _reader_at(source: str, section: str | None, key: str, value: Any) -> Reader:
    """A :class:`~companion.config.Reader` holding one value at ``[section] key`` of ``source``, so a list
    element (``cable_length_m[1]``) or a distribution's field (``payload_mass_kg: low``) is read and reported
    like any key of the file."""
    return Reader({key: value} if section is None else {section: {key: value}}, source)


def _f(name, doc, low=None, low_open=False, high=None, expression=False):
    return Axis(name, "float", doc, low=low, low_open=low_open, high=high, expression=expression)


#: every sweep axis, by name (docs/sweep.md has the same table)
AXES: dict[str, Axis] = {a.name: a for a in (
    Axis("controller", "choice", "Controller A, B, C (ch. 3) or D, E (ch. 4 MPC)", choices=_CONTROLLERS),
    _f("cable_length_m", "unstretched cable length l_1^0 [m] (Table 3.1 cable, eq. (3.9))", 0.0, True),
    _f("payload_mass_kg", "payload mass m^p [kg]", 0.0, True),
    _f("quad_mass_kg", "quadrotor mass m^q [kg]", 0.0, True),
    Axis("shaper", "choice", "shaper kind of the base scenario's schedule (sec. 2.1)", choices=_SHAPERS),
    _f("td_error_factor", "T_d used by the shaper and Controller B/C's swing prediction = factor x the true "
       "T_d of eq. (3.20) (sec. 3.3.1.1)", 0.0, True),
    _f("noise_sigma_position_m", "payload position noise sigma [m] (sec. 3.4.3)", 0.0),
    _f("noise_sigma_velocity_m_s", "payload velocity noise sigma [m/s] (sec. 3.4.3)", 0.0),
    Axis("noise_seed", "int", "measurement-noise seed", low=0),
    Axis("noise", "bool", "measurement noise on/off"),
    _f("wind_speed_m_s", "mean horizontal wind speed [m/s] (acts through the payload drag)", 0.0),
    _f("wind_direction_deg", "direction the wind blows FROM, clockwise from north [deg] (meteorological)"),
    _f("wind_gust_m_s", "sinusoidal gust amplitude along the mean wind [m/s]", 0.0),
    _f("wind_gust_period_s", "gust period [s]", 0.0, True),
    _f("payload_drag_coefficient_N_s2_m2", "payload quadratic drag coefficient [N s^2/m^2]; wind needs > 0", 0.0),
    _f("gains_scale", "factor on every gain matrix of Table 3.2 (K^oscil, K^path, K^att)", 0.0, True),
    _f("oscillation_gains_scale", "factor on K_p^oscil, K_d^oscil (eq. (3.21))", 0.0, True),
    _f("position_gains_scale", "factor on K_p, K_d, K_i^path (eq. (3.35))", 0.0, True),
    _f("attitude_gains_scale", "factor on K_R, K_Omega, K_I^att (eq. (3.42))", 0.0, True),
    _f("model_scale", "factor on m^q, m^p, J^q in the control law (0.9 in sec. 3.4.3)", 0.0, True),
    _f("controller_rate_hz", "controller rate [Hz]", 0.0, True),
    _f("attitude_rate_hz", "attitude-stage rate [Hz] (>= controller rate; A-C only)", 0.0, True),
    _f("record_rate_hz", "history rows per second (the metrics are computed on them)", 0.0, True),
    _f("physics_dt_s", "plant RK4 step [s]", 0.0, True, high=0.0029),
    _f("initial_swing_velocity_m_s", "payload velocity relative to the quadrotor at t = 0 [m/s], along "
       "initial_swing_direction_deg; a number, an expression of g, cable_length_m, pendulum_length_m, "
       "payload_mass_kg, quad_mass_kg, or a named rule (swing_to_horizontal = sqrt(2 g l0), Table 3.3)",
       expression=True),
    _f("initial_swing_direction_deg", "direction of the initial swing velocity, clockwise from north [deg]"),
    Axis("payload_source", "choice", "payload measurement: direct (sec. 3.4.3) or camera (sec. 5.3)",
         choices=_PAYLOAD_SOURCES),
)}

_DISTS = {"uniform": ("low", "high"), "loguniform": ("low", "high"), "normal": ("mean", "std"),
          "randint": ("low", "high"), "choice": ("values",)}


# -- expressions ----------------------------------------------------------------------------------
_BINOPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
           ast.Pow: operator.pow}
_UNOPS = {ast.USub: operator.neg, ast.UAdd: operator.pos}
_FUNCS: dict[str, Callable] = {"sqrt": math.sqrt, "sin": math.sin, "cos": math.cos, "tan": math.tan,
                               "exp": math.exp, "log": math.log, "abs": abs, "min": min, "max": max,
                               "radians": math.radians, "degrees": math.degrees}
_CONSTS = {"pi": math.pi, "e": math.e}
EXPRESSION_VARIABLES = ("g", "cable_length_m", "pendulum_length_m", "payload_mass_kg", "quad_mass_kg")


class _ExpressionError(ValueError):
    """A malformed expression (as opposed to a math error while evaluating a valid one)."""


def _eval_node(node: ast.AST, env: Mapping[str, float]) -> float:
    if isinstance(node, ast.Expression):
        return _eval_node(node.body, env)
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.Name):
        if node.id in env:
            return float(env[node.id])
        if node.id in _CONSTS:
            return _CONSTS[node.id]
        raise _ExpressionError(f"unknown name {node.id!r} (known: {', '.join(EXPRESSION_VARIABLES + tuple(_CONSTS))})")
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        return _BINOPS[type(node.op)](_eval_node(node.left, env), _eval_node(node.right, env))
    if isinstance(node, ast.UnaryOp) and type(node.op) in _UNOPS:
        return _UNOPS[type(node.op)](_eval_node(node.operand, env))
    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCS
            and not node.keywords):
        return float(_FUNCS[node.func.id](*(_eval_node(a, env) for a in node.args)))
    raise _ExpressionError(f"unsupported expression element {ast.dump(node)[:40]!r} "
                     f"(numbers, + - * / **, {', '.join(_FUNCS)})")


#: the longest expression a spec may hold (characters): parsing is bounded before it starts
MAX_EXPRESSION_CHARS = 256


def evaluate_expression(expr: str, env: Mapping[str, float]) -> float:
    """Value of an arithmetic expression (or a named rule) over ``env``; ValueError if malformed."""
    expr = SWING_VELOCITY_RULES.get(expr.strip(), expr)
    if len(expr) > MAX_EXPRESSION_CHARS:
        raise _ExpressionError(f"expression of {len(expr)} characters: at most {MAX_EXPRESSION_CHARS}")
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except (SyntaxError, RecursionError, MemoryError):
        raise _ExpressionError(f"not a valid expression: {expr[:40]!r}{'...' if len(expr) > 40 else ''}") from None
    try:
        v = _eval_node(tree, env)
    except _ExpressionError:
        raise
    except (RecursionError, MemoryError):
        raise _ExpressionError(f"expression nested too deeply: {expr[:40]!r}...") from None
    except (ArithmeticError, TypeError, ValueError) as exc:   # e.g. sqrt of a negative number
        raise ValueError(f"{expr!r}: {exc}") from None
    if not math.isfinite(v):
        raise ValueError(f"{expr!r} is not finite")
    return v


def _check_expression(expr: str) -> None:
    """Syntax and names only: the values come with each case (a math error is reported there)."""
    try:
        evaluate_expression(expr, {k: 1.0 for k in EXPRESSION_VARIABLES})
    except _ExpressionError:
        raise
    except ValueError:
        pass



# -- sizes ----------------------------------------------------------------------------------------
#: default ``--max-cases``: more cases are refused before any is expanded
MAX_CASES = 100_000
#: the costliest case accepted: duration x the highest of its controller, attitude, record and
#: physics rates (a 60 s case at 1 kHz physics is 6e4; 1e9 Hz or 1e-12 s steps are refused)
MAX_CASE_STEPS = 5e7


def case_steps(base, duration_s: float, params: Mapping[str, Any]) -> float:
    """Steps one case takes: ``duration_s`` x the highest of its rates (base scenario's where not given)."""
    def num(key, default):
        v = params.get(key, default)
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else float(default or 0.0)
    rates = [num("controller_rate_hz", getattr(base, "controller_rate_hz", 100.0)),
             num("attitude_rate_hz", getattr(base, "attitude_rate_hz", None) or 0.0),
             num("record_rate_hz", getattr(base, "record_rate_hz", None) or 0.0)]
    dt = num("physics_dt_s", getattr(base, "physics_dt_s", None) or 0.0)
    if dt > 0:
        rates.append(1.0 / dt)
    return float(duration_s) * max(rates)


# -- the spec -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One run of a sweep: its id (stable hash), position in the sweep, draw index and parameters."""

    case_id: str
    index: int
    draw: int
    params: Mapping[str, Any]


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep spec (module docstring)."""

    name: str
    base: str
    base_scenario: Any                       # sim_bridge.sim.scenario.Scenario
    duration_s: float
    grid: Mapping[str, tuple]                # axis -> values (a fixed value is a one-value axis)
    random: Mapping[str, Mapping[str, Any]]  # axis -> {"dist": ..., ...}
    samples: int = 0
    seed: int = 0
    source: str = "<spec>"

    @property
    def axes(self) -> list[str]:
        """Parameter columns in order: grid axes (file order), then random axes."""
        return list(self.grid) + [a for a in self.random if a not in self.grid]

    @property
    def varying_grid_axes(self) -> list[str]:
        return [a for a, vs in self.grid.items() if len(vs) > 1]

    @property
    def n_cases(self) -> int:
        return math.prod(len(v) for v in self.grid.values()) * max(1, self.samples)

    def check_size(self, max_cases: int = MAX_CASES) -> None:
        """Refuse (ValueError, before any case is expanded) more than ``max_cases`` cases, or a case whose
        cost (:func:`case_steps`) exceeds :data:`MAX_CASE_STEPS` at the largest rates of its axes."""
        n = self.n_cases
        if n > max_cases:
            raise Reader({}, self.source).error(None, None, f"{n} cases, more than --max-cases {max_cases}; "
                                                             "shrink the grid or raise --max-cases")
        worst = {}
        for axis in ("controller_rate_hz", "attitude_rate_hz", "record_rate_hz"):
            vals = list(self.grid.get(axis, ())) + [self.random[axis].get("high")] if axis in self.random \
                else list(self.grid.get(axis, ()))
            nums = [v for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool)]
            if nums:
                worst[axis] = max(nums)
        dts = [v for v in self.grid.get("physics_dt_s", ()) if isinstance(v, (int, float))]
        if "physics_dt_s" in self.random and isinstance(self.random["physics_dt_s"].get("low"), (int, float)):
            dts.append(self.random["physics_dt_s"]["low"])
        if dts:
            worst["physics_dt_s"] = min(dts)
        steps = case_steps(self.base_scenario, self.duration_s, worst)
        if steps > MAX_CASE_STEPS:
            raise Reader({}, self.source).error(
                None, None, f"a case would take {steps:.3g} steps (duration x the highest of the controller, "
                f"attitude, record and physics rates {worst or ''}), more than {MAX_CASE_STEPS:.3g}; "
                "refused before starting")

    def cases(self) -> list[Case]:
        """Every case, grid points in file order (last axis fastest), draws innermost."""
        draws = [self._draw(i) for i in range(self.samples)] if self.samples else [{}]
        veh = self.base_scenario.vehicle()
        base_env = {"g": veh.gravity_m_s2, "cable_length_m": veh.cables[0].unstretched_length_m,
                    "payload_mass_kg": veh.payload_mass_kg, "quad_mass_kg": veh.quad_mass_kg}
        attach = veh.pendulum_length_m - veh.cables[0].unstretched_length_m
        digest = scenario_digest(self.base_scenario)
        out, seen = [], {}
        names = list(self.grid)
        for point in itertools.product(*(self.grid[n] for n in names)):
            for d, drawn in enumerate(draws):
                params = dict(zip(names, point))
                params.update(drawn)
                v = params.get("initial_swing_velocity_m_s")
                if isinstance(v, str):
                    env = {**base_env, **{k: params[k] for k in ("cable_length_m", "payload_mass_kg",
                                                                  "quad_mass_kg") if k in params}}
                    env["pendulum_length_m"] = env["cable_length_m"] + attach
                    try:
                        params["initial_swing_velocity_m_s"] = evaluate_expression(v, env)
                    except ValueError as exc:
                        raise Reader({}, self.source).error("grid", "initial_swing_velocity_m_s", str(exc)) from None
                self._check_combination(params)
                cid = case_id(digest, self.duration_s, params)
                if cid in seen:
                    raise Reader({}, self.source).error("grid", None, f"cases {seen[cid]} and {len(out)} have the "
                                                        f"same parameters {params}")
                seen[cid] = len(out)
                out.append(Case(cid, len(out), d, params))
        return out

    def _draw(self, i: int) -> dict:
        out = {}
        for axis, dist in self.random.items():
            rng = np.random.default_rng([self.seed, i, zlib.crc32(axis.encode())])
            kind = dist["dist"]
            if kind == "uniform":
                v = float(rng.uniform(dist["low"], dist["high"]))
            elif kind == "loguniform":
                v = float(math.exp(rng.uniform(math.log(dist["low"]), math.log(dist["high"]))))
            elif kind == "normal":
                v = float(rng.normal(dist["mean"], dist["std"]))
            elif kind == "randint":
                v = int(rng.integers(dist["low"], dist["high"], endpoint=True))
            else:                                                     # choice
                v = dist["values"][int(rng.integers(len(dist["values"])))]
            out[axis] = AXES[axis].check_value(self.source, "random", f"{axis}: draw {i}", v)
        return out

    def _check_combination(self, params: Mapping[str, Any]) -> None:
        sc = self.base_scenario
        wind = any(k in params and params[k] for k in ("wind_speed_m_s", "wind_gust_m_s"))
        drag = params.get("payload_drag_coefficient_N_s2_m2",
                          float(sc.plant.get("payload_drag_coefficient_N_s2_m2", 0.0)))
        if wind and not drag > 0:
            raise Reader({}, self.source).error("grid", "payload_drag_coefficient_N_s2_m2",
                                                "wind acts on the payload through its drag; give a coefficient "
                                                "> 0 here or in the base's [plant]")


def scenario_digest(scenario) -> str:
    """Hash of a scenario's content (not of where its file lies)."""
    d = dataclasses.asdict(scenario)
    d.pop("source", None)
    if scenario.schedule is not None:
        d["schedule"] = scenario.schedule.to_dict()          # its content, not where its file lies
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()


def case_id(base_digest: str, duration_s: float, params: Mapping[str, Any]) -> str:
    """Stable id of a case: sha256 of the base's content, the duration and the parameters (16 hex)."""
    blob = json.dumps({"v": CASE_HASH_VERSION, "base": base_digest, "duration_s": float(duration_s),
                       "params": dict(params)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def builtin_specs() -> dict[str, Path]:
    """Shipped specs (``companion/data/sweeps/*.toml``) by stem: ``table3_3``, ``table3_4``."""
    d = resources.files("companion") / "data" / "sweeps"
    try:
        return {p.name[:-5]: Path(str(p)) for p in d.iterdir() if p.name.endswith(".toml")}
    except (FileNotFoundError, NotADirectoryError):
        return {}


def load_spec(path_or_name: str | Path, max_cases: int = MAX_CASES) -> SweepSpec:
    """Read and validate a spec file (or a shipped spec by name); ValueError ``FILE: [section] field: ...``
    (also for more than ``max_cases`` cases or a case too costly: :meth:`SweepSpec.check_size`)."""
    s = str(path_or_name)
    builtins = builtin_specs()
    path = builtins[s] if s in builtins else Path(s)
    data = load_toml(path, f"sweep spec (shipped: {', '.join(sorted(builtins))})")
    return parse_spec(data, source=str(path), base_dir=path.parent, max_cases=max_cases)


def parse_spec(data: Mapping[str, Any], source: str = "<spec>", base_dir: str | Path | None = None,
               max_cases: int = MAX_CASES) -> SweepSpec:
    """Validate the mapping of a spec file (module docstring for the format); every field through
    :class:`companion.config.Reader` (errors ``FILE: [section] field: message``)."""
    r = Reader(data, source)
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise r.error(None, unknown[0], f"unknown key; known: {', '.join(sorted(_TOP))}")
    name = r.raw(None, "name", None)
    if not isinstance(name, str) or not name.strip():
        raise r.error(None, "name", "missing or not a non-empty string")
    base, sc = _read_base(r, base_dir)
    duration = AXES_DURATION.check(r, None, "duration_s") if r.has(None, "duration_s") else sc.duration_s
    sc = sc.replace(duration_s=duration)
    grid = _read_grid(r)
    samples, seed, random = _read_random(r, grid)
    if ("shaper" in grid or "shaper" in random) and sc.schedule is None:
        raise r.error("grid", "shaper", f"the base scenario {base!r} flies no maneuver; "
                      "a shaper needs a base with [[maneuver]]s (sim2, sim3, ...)")
    spec = SweepSpec(name=name.strip(), base=base, base_scenario=sc, duration_s=duration, grid=grid,
                     random=random, samples=samples, seed=seed, source=source)
    spec.check_size(max_cases)        # sizes first: nothing expanded for a spec too large
    spec.cases()                      # every combination valid and distinct, expressions evaluable
    return spec


AXES_DURATION = Axis("duration_s", "float", "simulated duration [s]", low=0.0, low_open=True)


def _read_base(r: Reader, base_dir: str | Path | None):
    """``(base, scenario)``: ``base`` as written and the scenario it names (a built-in or a TOML path relative
    to the spec's folder), loaded and validated."""
    from sim_bridge.sim.scenario import BUILTIN, Scenario

    base = r.raw(None, "base", None)
    if not isinstance(base, str) or not base.strip():
        raise r.error(None, "base", f"missing; give a built-in scenario ({', '.join(BUILTIN)}) "
                      "or a scenario TOML path")
    if base in BUILTIN:
        scenario_ref = base
    else:
        p = Path(base)
        scenario_ref = str(p if p.is_absolute() else (Path(base_dir or ".") / p).resolve())
        if not Path(scenario_ref).is_file():
            raise r.error(None, "base", f"{base!r} is neither a built-in scenario ({', '.join(BUILTIN)}) "
                          "nor a scenario file")
    try:
        return base, Scenario.load(scenario_ref)
    except ValueError as exc:
        raise r.error(None, "base", str(exc)) from None


def _read_grid(r: Reader) -> dict[str, tuple]:
    """``[grid]``: axis -> its checked, distinct values in file order (a bare value is a one-value axis)."""
    grid: dict[str, tuple] = {}
    for axis, vals in r.section("grid").items():
        if axis not in AXES:
            raise r.error("grid", axis, f"unknown axis; known: {', '.join(AXES)}")
        if isinstance(vals, Mapping):
            raise r.error("grid", axis, "expected a list of values or one value (distributions go in [random])")
        if not isinstance(vals, list):
            checked = (AXES[axis].check(r, "grid", axis),)
        elif not vals:
            raise r.error("grid", axis, "empty list")
        elif len(vals) == 1:
            checked = (AXES[axis].check_value(r.source, "grid", axis, vals[0]),)
        else:
            checked = tuple(AXES[axis].check_value(r.source, "grid", f"{axis}[{i}]", v) for i, v in enumerate(vals))
        if len(set(checked)) != len(checked):
            raise r.error("grid", axis, f"repeated value in {list(vals)}")
        grid[axis] = checked
    return grid


def _read_random(r: Reader, grid: Mapping[str, tuple]) -> tuple[int, int, dict[str, dict]]:
    """``[random]``: ``(samples, seed, axis -> distribution)``; a drawn axis is not also a grid axis."""
    rnd = r.section("random")
    samples = r.integer("random", "samples", 0, minimum=0)
    seed = r.integer("random", "seed", 0, minimum=0)
    random: dict[str, dict] = {}
    for axis, dist in rnd.items():
        if axis in ("samples", "seed"):
            continue
        if axis not in AXES:
            raise r.error("random", axis, f"unknown axis; known: {', '.join(AXES)}")
        if axis in grid:
            raise r.error("random", axis, "also a [grid] axis; an axis is either a grid axis or drawn")
        random[axis] = _parse_dist(r, axis, dist)
    if random and not samples:
        raise r.error("random", "samples", f"must be > 0 when axes are drawn ({', '.join(random)})")
    return samples, seed, random


def _parse_dist(r: Reader, axis_name: str, dist: Any) -> dict:
    """``[random] AXIS = { dist = ..., ... }`` checked against the axis; its fields are reported as
    ``FILE: [random] AXIS: field: message``."""
    axis = AXES[axis_name]
    if not isinstance(dist, Mapping):
        raise r.error("random", axis_name, f"expected {{ dist = \"uniform\", low = ..., high = ... }} "
                      f"(dists: {', '.join(_DISTS)}), got {dist!r}")
    d = Reader({"random": {f"{axis_name}: {k}": v for k, v in dist.items()}}, r.source)

    def key(k: str) -> str:
        return f"{axis_name}: {k}"
    kind = dist.get("dist")
    if kind not in _DISTS:
        raise d.error("random", key("dist"), f"expected one of {', '.join(_DISTS)}, got {kind!r}")
    need = _DISTS[kind]
    extra = sorted(set(dist) - {"dist", *need})
    if extra:
        raise d.error("random", key(extra[0]), f"unknown key for dist = {kind!r}; expected {', '.join(need)}")
    if kind == "choice":
        vals = dist.get("values")
        if not isinstance(vals, list) or not vals:
            raise d.error("random", key("values"), "expected a non-empty list")
        return {"dist": kind, "values": [axis.check_value(r.source, "random", key(f"values[{i}]"), v)
                                         for i, v in enumerate(vals)]}
    if axis.kind not in ("float", "int") or (kind == "randint") != (axis.kind == "int"):
        what = "randint" if axis.kind == "int" else ("choice" if axis.kind != "float" else
                                                      "uniform, loguniform or normal")
        raise d.error("random", key("dist"), f"{kind!r} does not fit this axis; use {what}")
    out: dict[str, Any] = {"dist": kind, **{k: d.number("random", key(k)) for k in need}}
    _check_dist_bounds(d, axis, axis_name, kind, out)
    if kind == "randint":
        out["low"], out["high"] = int(out["low"]), int(out["high"])
    return out


def _check_dist_bounds(d: Reader, axis: Axis, axis_name: str, kind: str, out: Mapping[str, float]) -> None:
    """A distribution's parameters are ordered and, where they bound the draws, inside the axis's range."""
    def key(k: str) -> str:
        return f"{axis_name}: {k}"
    if kind == "randint" and not all(float(out[k]).is_integer() for k in _DISTS[kind]):
        raise d.error("random", key("low, high"), "expected integers")
    if kind in ("uniform", "loguniform", "randint") and not out["low"] < out["high"]:
        raise d.error("random", key("high"), f"must be > low ({out['low']:g}), got {out['high']:g}")
    if kind == "loguniform" and not out["low"] > 0:
        raise d.error("random", key("low"), f"must be > 0 for loguniform, got {out['low']:g}")
    if kind == "normal" and not out["std"] >= 0:
        raise d.error("random", key("std"), f"must be >= 0, got {out['std']:g}")
    if kind in ("uniform", "loguniform", "randint"):
        for k in ("low", "high"):
            axis.check_value(d.source, "random", key(k), int(out[k]) if kind == "randint" else out[k])


# -- one case -> the inputs of simulate ---------------------------------------------------------
#: axes that are plain fields of the Scenario (axis -> field)
_SCENARIO_FIELDS = {"controller_rate_hz": "controller_rate_hz", "attitude_rate_hz": "attitude_rate_hz",
                    "record_rate_hz": "record_rate_hz", "physics_dt_s": "physics_dt_s", "model_scale": "model_scale",
                    "noise_sigma_position_m": "sigma_position_m", "noise_sigma_velocity_m_s": "sigma_velocity_m_s",
                    "noise_seed": "noise_seed", "noise": "noise_enabled", "payload_source": "payload_source"}
#: axes that are keys of the scenario's [plant] table (PlantConfig) as they are
_PLANT_KEYS = {"wind_gust_m_s": "wind_gust_amplitude_m_s", "wind_gust_period_s": "wind_gust_period_s",
               "payload_drag_coefficient_N_s2_m2": "payload_drag_coefficient_N_s2_m2"}


def case_inputs(base, params: Mapping[str, Any]) -> tuple[Any, str, dict]:
    """``(scenario, controller, simulate keyword arguments)`` of one case (pure).

    ``base`` is the spec's base scenario (duration already applied); ``params``
    a case's parameter dict (axes of :data:`AXES`, expressions already evaluated).
    Each step below takes its axes out of the case's parameters; one left over is an error.
    """
    p = dict(params)
    sc = base
    veh_over = {k: p.pop(k) for k in ("cable_length_m", "payload_mass_kg", "quad_mass_kg") if k in p}
    if veh_over:
        sc = sc.with_vehicle(**veh_over)
    controller = str(p.pop("controller", "C"))
    sc = sc.replace(**{_SCENARIO_FIELDS[k]: p.pop(k) for k in list(p) if k in _SCENARIO_FIELDS})
    sc = _with_wind(sc, p)
    sc = _with_initial_swing(sc, p)
    sc = _with_gain_scales(sc, p)
    sc, kw = _with_shaper_period(sc, p, controller)
    if p:
        raise ValueError(f"case_inputs: unhandled parameter(s) {sorted(p)}")
    return sc, controller, kw


def _with_wind(sc, p: dict):
    """Wind (PlantConfig's mean wind, blowing FROM ``wind_direction_deg``, plus a gust along it), acting through
    the payload drag; pops the wind and drag axes."""
    plant = dict(sc.plant)
    if any(k in p for k in ("wind_speed_m_s", "wind_direction_deg")):
        speed = p.pop("wind_speed_m_s", math.hypot(*plant.get("wind_velocity_m_s", (0.0, 0.0, 0.0))[:2]))
        frm = math.radians(p.pop("wind_direction_deg", 0.0))
        down = float(plant.get("wind_velocity_m_s", (0.0, 0.0, 0.0))[2])
        plant["wind_velocity_m_s"] = (-speed * math.cos(frm), -speed * math.sin(frm), down)  # blows FROM frm
    for k, key in _PLANT_KEYS.items():
        if k in p:
            plant[key] = p.pop(k)
    return sc.replace(plant=plant) if plant != dict(sc.plant) else sc


def _with_initial_swing(sc, p: dict):
    """The initial swing disturbance ``v^p - v^q`` at t = 0: speed and direction (clockwise from north)."""
    if "initial_swing_velocity_m_s" not in p and "initial_swing_direction_deg" not in p:
        return sc
    cur = sc.payload_relative_velocity_m_s
    v = p.pop("initial_swing_velocity_m_s", math.hypot(cur[0], cur[1]))
    a = math.radians(p.pop("initial_swing_direction_deg", 0.0))
    return sc.replace(payload_relative_velocity_m_s=(v * math.cos(a), v * math.sin(a), cur[2]))


def _with_gain_scales(sc, p: dict):
    """Factors on the Table 3.2 matrices: K^oscil (eq. (3.21)), K^path (eq. (3.35)), K^att (eq. (3.42)), each
    times ``gains_scale``; ``make_controller`` takes the scaled ``ControllerGains`` wherever it takes a file."""
    scales = {g: p.pop(f"{g}_gains_scale", 1.0) * p.get("gains_scale", 1.0)
              for g in ("oscillation", "position", "attitude")}
    p.pop("gains_scale", None)
    if all(s == 1.0 for s in scales.values()):
        return sc
    from companion.control.gains import ControllerGains
    g0 = ControllerGains.from_toml(sc.gains_file)

    def mul(v, s):
        return tuple(s * c for c in v)
    g1 = g0.replace(osc_kp_N=mul(g0.osc_kp_N, scales["oscillation"]),
                    osc_kd_N_s=mul(g0.osc_kd_N_s, scales["oscillation"]),
                    pos_kp_N_per_m=mul(g0.pos_kp_N_per_m, scales["position"]),
                    pos_kd_N_s_per_m=mul(g0.pos_kd_N_s_per_m, scales["position"]),
                    pos_ki_N_per_m_s=mul(g0.pos_ki_N_per_m_s, scales["position"]),
                    att_kr_Nm=mul(g0.att_kr_Nm, scales["attitude"]),
                    att_komega_Nm_s=mul(g0.att_komega_Nm_s, scales["attitude"]),
                    att_ki_Nm=mul(g0.att_ki_Nm, scales["attitude"]))
    return sc.replace(gains_file=g1)


def _with_shaper_period(sc, p: dict, controller: str):
    """``(scenario, simulate keywords)`` with the shaper kind and the T_d error: the shaper and the swing
    prediction share the designed T_d = factor x the nominal (sec. 3.3.1.1; the schedule's period, its
    cable's eq. (3.20) period, or the vehicle's)."""
    from companion.pendulum import point_mass_length

    kw: dict[str, Any] = {}
    shaper = p.pop("shaper", None)
    factor = p.pop("td_error_factor", 1.0)
    if shaper is None and factor == 1.0:
        return sc, kw
    veh = sc.vehicle()
    sched = sc.schedule.to_dict() if sc.schedule is not None else None
    sh = dict(sched.get("shaper", {"kind": "none"})) if sched else {}
    nominal = veh.swing_period_s
    if sh.get("period_s") is not None:
        nominal = float(sh["period_s"])
    elif sh.get("cable_length_m") is not None:
        from companion.pendulum import point_mass_period
        nominal = point_mass_period(float(sh["cable_length_m"]), veh.gravity_m_s2)
    period = factor * nominal
    if sched is not None:
        if shaper is not None:
            sh["kind"] = shaper
        sh.pop("cable_length_m", None)
        sh["period_s"] = period
        sched["shaper"] = sh
        sc = sc.replace(schedule=Schedule.from_dict(sched, source=sc.schedule.source))
    if controller in ("A", "B", "C") or factor != 1.0:     # D/E: their pendulum model's T_d
        kw["controller_options"] = {"swing_period_s": period,
                                    "pendulum_length_m": point_mass_length(period, veh.gravity_m_s2)}
    return sc, kw
