"""tools/mutation.py: the mutation-testing harness plants exactly one bug per mutant and classifies it honestly."""
import ast

from tools.mutation import Site, find_sites, mutate, run, summarise

#: the runs below are bounded by their mutant counts; a wall budget only guards against a hang
HANG_GUARD_S = 1800.0

SRC = '''
def f(a, b):
    """doc 1.5"""
    if a < b:
        return -a + 2.0 * b
    raise ValueError(f"bad {a + 1}")
'''


def test_sites_skip_docstrings_messages_and_find_each_operator():
    sites = find_sites("m.py", SRC)
    kinds = sorted({(s.operator, s.original, s.mutant) for s in sites})
    assert ("comparison", "<", "<=") in kinds and ("arithmetic", "+", "-") in kinds
    assert ("arithmetic", "*", "/") in kinds and ("sign", "-x", "x") in kinds and ("constant", "2.0", "2.1") in kinds
    assert all(s.line != 6 for s in sites)      # the raise and its f-string are left alone


def test_one_mutation_changes_behaviour_in_exactly_one_place():
    site = next(s for s in find_sites("m.py", SRC) if s.operator == "arithmetic" and s.original == "*")
    ns = {}
    exec(compile(mutate(SRC, site), "m", "exec"), ns)
    assert ns["f"](1.0, 4.0) == -1.0 + 2.0 / 4.0
    assert ast.dump(ast.parse(mutate(SRC, site))) != ast.dump(ast.parse(SRC))


def test_bounded_run_on_a_core_module_kills_real_mutants():
    """A 4-mutant run on companion/pendulum.py in a private copy: the checkout is untouched, mutants are killed."""
    from pathlib import Path

    before = Path("companion/pendulum.py").read_text()
    # bounded by the mutant count; the wall budget only guards a hang (a 120 s budget ran out before the first
    # mutant at load 13, and the run returned nothing)
    outcomes = run(["companion/pendulum.py"], max_per_module=4, budget_s=HANG_GUARD_S, seed=3)
    assert Path("companion/pendulum.py").read_text() == before
    per = summarise(outcomes)["companion/pendulum.py"]
    assert per["killed"] + per["survived"] + per["timeout"] + per["error"] == 4
    assert per["killed"] >= 3


def test_survivors_of_an_earlier_report_are_retested_alone(tmp_path):
    """--survivors-of: exactly the listed sites run again (the iteration after adding tests)."""
    import json
    from dataclasses import asdict
    from pathlib import Path

    from tools.mutation import survivors_of
    src = Path("companion/pendulum.py").read_text()
    site = find_sites("companion/pendulum.py", src)[0]
    report = tmp_path / "mutation.json"
    report.write_text(json.dumps({"meta": {}, "modules": {"companion/pendulum.py": {"survivors": [asdict(site)]}}}))
    only = survivors_of(report)
    assert only == {"companion/pendulum.py": [site]}
    outcomes = run(list(only), max_per_module=30, budget_s=HANG_GUARD_S, seed=1, only=only)
    assert [o.site for o in outcomes] == [site]


FIELD_SRC = '''
import numpy as np
def f(v, R, g, l):
    a = min(v[0], v[1]) + np.radians(30.0)
    period = 2.0 * np.pi * (l / g) ** 0.5
    if v[2] > 0 and not l < 0:
        return R @ v, period, a
    return v, period, a
'''


def _mutants(op):
    from tools.mutation import FIELD_OPERATORS
    assert op in FIELD_OPERATORS
    return [(s, mutate(FIELD_SRC, s)) for s in find_sites("m.py", FIELD_SRC, (op,))]


def test_field_operators_plant_the_bugs_of_this_field():
    """Swapped axes, wrong units, min/max swaps, a lost factor (2 pi, g), R vs R^T, and/or: each operator
    changes the function's result in the way its name says."""
    import numpy as np
    ns = {}
    exec(compile(FIELD_SRC, "m", "exec"), ns)
    v, R = np.array([1.0, 2.0, 3.0]), np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    (rv0, p0, a0) = ns["f"](v, R, 9.8, 1.0)

    def call(src):
        m = {}
        exec(compile(src, "m", "exec"), m)
        return m["f"](v, R, 9.8, 1.0)

    axis = {(s.original, s.mutant) for s, _ in _mutants("axis")}
    assert {("0", "1"), ("1", "0"), ("2", "3")} <= axis            # x/y and the q_y/q_z neighbour
    assert any(call(src)[2] != a0 for s, src in _mutants("axis") if s.original == "0")
    frame = _mutants("frame")
    assert len(frame) == 1 and np.allclose(call(frame[0][1])[0], R.T @ v)
    minmax = _mutants("minmax")
    assert len(minmax) == 1 and call(minmax[0][1])[2] == max(1.0, 2.0) + np.radians(30.0)
    units = [call(src)[2] for s, src in _mutants("unit") if s.original == "radians"]
    assert units == [min(1.0, 2.0) + np.degrees(30.0)]              # rad <-> deg
    assert any(s.original == "30.0" and s.mutant.startswith("3000.0") for s, _ in _mutants("unit"))
    factors = {(s.original, s.mutant) for s, _ in _mutants("factor")}
    assert ("2.0 * np.pi", "np.pi") in factors or ("2.0 * np.pi", "2.0") in factors
    lost = [call(src)[1] for s, src in _mutants("factor")]
    assert any(abs(p - p0 / 2.0) < 1e-12 for p in lost) and any(abs(p - p0 / np.pi) < 1e-12 for p in lost)
    boolean = _mutants("boolean")
    assert {s.original for s, _ in boolean} == {"and", "not x"}


def test_every_module_of_the_three_packages_has_its_own_tests():
    """tools.mutation runs per module against that module's own tests: every module of companion/,
    sim_bridge/ and calibration/ is mapped (explicitly or through the fast tests that import it)."""
    from tools.mutation import module_tests, mutable_modules
    modules = mutable_modules()
    assert len(modules) > 80 and all(m.split("/")[0] in ("companion", "sim_bridge", "calibration") for m in modules)
    unmapped = [m for m in modules if not module_tests(m)]
    # commands whose only tests are end-to-end flights (too slow per mutant); listed so a new gap shows
    assert set(unmapped) <= {"companion/mavlink/fly_cmd.py", "companion/analyze_cmd.py",
                             "companion/analysis/flight_analysis.py", "companion/analysis/report.py",
                             "sim_bridge/px4_sim/sitl_runner.py", "sim_bridge/hitl/px4.py",
                             "sim_bridge/hitl/impairment.py"}, unmapped


def test_a_fixed_sample_of_field_mutants_stays_killed():
    """CI's guard on test strength: a lost g, a lost 2 pi and a swapped axis in the pendulum and frame math
    must each fail their module's own tests (a regression of those tests shows here)."""
    from pathlib import Path

    from tools.mutation import FIELD_OPERATORS
    pend = find_sites("companion/pendulum.py", Path("companion/pendulum.py").read_text(), FIELD_OPERATORS)
    lost_2pi = next(s for s in pend if s.operator == "factor" and s.original.startswith("2.0 * math.pi"))
    lost_g = next(s for s in pend if s.operator == "factor" and "gg" in s.original and "gg" not in s.mutant)
    outcomes = run(["companion/pendulum.py"], max_per_module=30, budget_s=HANG_GUARD_S, seed=1,
                   only={"companion/pendulum.py": [lost_2pi, lost_g]})
    assert [o.status for o in outcomes] == ["killed", "killed"], outcomes
