"""The architecture's length rule: no function over 80 lines (AST ``end_lineno - lineno + 1``, docstring included)
in companion/, sim_bridge/, calibration/ and tools/ outside the numba-compiled kernels (Controller C's single-rate
step and the plant's right-hand side, eqs. (3.5)-(3.19), which are compiled as one body each)."""
from __future__ import annotations

import ast
from pathlib import Path


ROOT = Path(__file__).resolve().parents[2]
MAX_LINES = 80
PACKAGES = ("companion", "sim_bridge", "calibration", "tools")
FILES = sorted(str(p.relative_to(ROOT)) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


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


def test_no_function_over_80_lines_outside_the_compiled_kernels():
    found = [f"{path}: {name} ({n} lines)" for path in FILES
             for name, n in long_functions((ROOT / path).read_text(encoding="utf-8"))]
    assert found == [], "\n".join(found)


def test_the_length_checker_counts_docstrings_and_exempts_only_kernels():
    body = "\n".join(f"    x{i} = {i}" for i in range(79))
    src = (f'def long():\n    """doc"""\n{body}\n\n'
           f'@njit(cache=True)\ndef kernel():\n{body}\n    y = 1\n\n'
           f'class C:\n    async def method(self):\n    {body.replace(chr(10), chr(10) + "    ")}\n        y = 1\n')
    assert long_functions(src) == [("long", 81), ("method", 81)]
    assert long_functions("def short():\n    return 1\n") == []
