"""The package structure docs/architecture.md draws: imports point one way, commands are registered.

``sim_bridge``, ``calibration`` and ``tools`` import ``companion``; nothing in ``companion/``
imports them (not at the top, not lazily inside a function, not by a module-name string
handed to ``importlib``). Checked on the source (AST), so a lazy import cannot hide."""
from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
OUTER = ("sim_bridge", "calibration", "tools")
_NAME = re.compile(r"^(%s)(\.|$)" % "|".join(OUTER))


def _docstring_nodes(tree) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                ids.add(id(body[0].value))
    return ids


def _violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    docs = _docstring_nodes(tree)
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            bad += [f"{path}:{node.lineno}: import {a.name}" for a in node.names if _NAME.match(a.name)]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and _NAME.match(node.module):
            bad.append(f"{path}:{node.lineno}: from {node.module} import ...")
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs
              and _NAME.match(node.value) and " " not in node.value):
            bad.append(f"{path}:{node.lineno}: module-name string {node.value!r}")
    return bad


def test_companion_never_imports_sim_bridge_calibration_or_tools():
    files = sorted((ROOT / "companion").rglob("*.py"))
    assert len(files) > 20
    bad = [v for f in files for v in _violations(f)]
    assert bad == [], "\n".join(bad)


def test_the_checker_sees_lazy_and_string_imports(tmp_path):
    p = tmp_path / "m.py"
    p.write_text('"""Docstring naming sim_bridge is fine."""\n'
                 "def f():\n    import sim_bridge.vehicle\n    from tools import bench\n"
                 "    return __import__('calibration.cli')\n")
    assert len(_violations(p)) == 3


def test_every_command_is_an_entry_point_with_the_command_interface():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    eps = data["project"]["entry-points"]["slungload.commands"]
    assert {"sim", "hitl", "fly", "serve", "reproduce", "bench", "calibrate"} <= set(eps)
    assert eps["hitl"].startswith("sim_bridge.")        # hitl composes both sides: it lives on the outer one
    from companion.cli import build_parser, commands
    assert set(eps) <= set(commands())
    import importlib
    for name, modname in eps.items():
        mod = importlib.import_module(modname)
        assert isinstance(mod.HELP, str) and callable(mod.add_arguments) and callable(mod.run), name
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(eps) <= set(sub.choices)


@pytest.mark.parametrize("pkg", OUTER)
def test_outer_packages_do_not_import_each_other_upwards(pkg):
    """sim_bridge and calibration may use companion; tools may use everything; calibration does
    not need sim_bridge, and sim_bridge does not need tools."""
    forbidden = {"sim_bridge": ("tools", "calibration"), "calibration": ("sim_bridge", "tools"),
                 "tools": ()}[pkg]
    bad = []
    for f in sorted((ROOT / pkg).rglob("*.py")):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                    [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else [])
            bad += [f"{f}:{node.lineno}: {m}" for m in mods if m.split(".")[0] in forbidden]
    assert bad == [], "\n".join(bad)
