"""tools/mutation.py: the mutation-testing harness plants exactly one bug per mutant and classifies it honestly."""
import ast

from tools.mutation import Site, find_sites, mutate, run, summarise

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
    outcomes = run(["companion/pendulum.py"], max_per_module=4, budget_s=120.0, seed=3)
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
    outcomes = run(list(only), max_per_module=30, budget_s=120.0, seed=1, only=only)
    assert [o.site for o in outcomes] == [site]
