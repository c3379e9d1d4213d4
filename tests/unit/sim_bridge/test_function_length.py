"""The architecture review's length rule on the loops and parsers split by meaning: no function over 80 lines
(AST ``end_lineno - lineno + 1``, docstring included) outside the numba-compiled kernels, in the files whose long
functions were split: the ``simulate`` loop and its compiled twin, the ``sim`` and ``px4-sim`` commands, the PX4
link's serve loop, the sweep spec and the chapter-2 gantry (eqs. (2.53)-(2.54))."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
MAX_LINES = 80
FILES = ("sim_bridge/sim/scenario.py", "sim_bridge/sim/command.py", "sim_bridge/sim/fast_loop.py",
         "sim_bridge/sweep/spec.py", "sim_bridge/px4_sim/command.py", "sim_bridge/px4_sim/link.py",
         "sim_bridge/plant/gantry.py")


def _compiled(node: ast.AST) -> bool:
    """A numba kernel: decorated ``@njit``, ``@numba.njit(...)``, ``@jit(...)``."""
    for d in node.decorator_list:
        f = d.func if isinstance(d, ast.Call) else d
        name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
        if name in ("njit", "jit"):
            return True
    return False


def long_functions(source: str, limit: int = MAX_LINES) -> list[tuple[str, int]]:
    """``(name, lines)`` of every function (methods and nested ones too) longer than ``limit``, kernels exempt."""
    return [(n.name, n.end_lineno - n.lineno + 1) for n in ast.walk(ast.parse(source))
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
            and n.end_lineno - n.lineno + 1 > limit and not _compiled(n)]


@pytest.mark.parametrize("path", FILES)
def test_no_function_over_80_lines_outside_the_compiled_kernels(path):
    assert long_functions((ROOT / path).read_text(encoding="utf-8")) == []


def test_the_length_checker_counts_docstrings_and_exempts_only_kernels():
    body = "\n".join(f"    x{i} = {i}" for i in range(79))
    src = (f'def long():\n    """doc"""\n{body}\n\n'
           f'@njit(cache=True)\ndef kernel():\n{body}\n    y = 1\n\n'
           f'class C:\n    async def method(self):\n    {body.replace(chr(10), chr(10) + "    ")}\n        y = 1\n')
    assert long_functions(src) == [("long", 81), ("method", 81)]
    assert long_functions("def short():\n    return 1\n") == []
