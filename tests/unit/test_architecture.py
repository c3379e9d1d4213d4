"""The package structure docs/architecture.md draws: imports point one way, commands are registered.

``sim_bridge``, ``calibration`` and ``tools`` import ``companion``; nothing in ``companion/``
imports them (not at the top, not lazily inside a function, not by a module-name string
handed to ``importlib``). Checked on the source (AST), so a lazy import cannot hide."""
from __future__ import annotations

import ast
import functools
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
OUTER = ("sim_bridge", "calibration", "tools")
_NAME = re.compile(r"^(%s)(\.|$)" % "|".join(OUTER))


def _parse(path: Path) -> ast.Module:
    """A file's syntax tree, parsed once per test process and content (the checks below walk the same ~400
    files; a checker's own test rewrites its files, so the text is the key)."""
    return _parse_text(path.read_text(), str(path))


@functools.lru_cache(maxsize=None)
def _parse_text(text: str, filename: str) -> ast.Module:
    return ast.parse(text, filename=filename)


def _docstring_nodes(tree) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                ids.add(id(body[0].value))
    return ids


def _violations(path: Path) -> list[str]:
    tree = _parse(path)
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
                 "def f():\n    import sim_bridge.vehicle.vehicle\n    from tools import bench\n"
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
        tree = _parse(f)
        for node in ast.walk(tree):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                    [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else [])
            bad += [f"{f}:{node.lineno}: {m}" for m in mods if m.split(".")[0] in forbidden]
    assert bad == [], "\n".join(bad)


# --- No import circles between files -------------------------------------------------------------
# The file-level import graph of the project's packages, read from the AST: every ``import`` and
# ``from ... import`` of a project module, at the top of a module or lazily inside a function (and
# under ``if TYPE_CHECKING:``), relative imports resolved. An import of a package is an edge to its
# ``__init__.py``; ``from pkg import name`` with ``name`` a submodule is an edge to that submodule.
GRAPH_PACKAGES = ("companion", "sim_bridge", "calibration", "tools")


def _modules_of(root: Path, packages) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under ``root/<package>``."""
    mods = {}
    for pkg in packages:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join(parts)] = f
    return mods


def _imported_modules(name: str, path: Path, mods: dict[str, Path]) -> list[tuple[int, str]]:
    """(line, module) of every project module ``name`` (at ``path``) imports, anywhere in the file."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []

    def project(dotted):                       # the longest prefix of ``dotted`` that is a project module
        parts = dotted.split(".")
        for n in range(len(parts), 0, -1):
            if ".".join(parts[:n]) in mods:
                return ".".join(parts[:n])
        return None

    for node in ast.walk(_parse(path)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, m) for a in node.names if (m := project(a.name))]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            for a in node.names:
                sub = f"{source}.{a.name}"
                if sub in mods:
                    found.append((node.lineno, sub))
                elif (m := project(source)):
                    found.append((node.lineno, m))
    return [(line, m) for line, m in found if m != name]


def import_graph(root: Path, packages=GRAPH_PACKAGES) -> dict[str, dict[str, int]]:
    """Module -> {imported project module: first line of that import}."""
    mods = _modules_of(root, packages)
    graph = {}
    for name, path in mods.items():
        edges = graph.setdefault(name, {})
        for line, target in _imported_modules(name, path, mods):
            edges.setdefault(target, line)
    return graph


def import_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """One cycle (``[a, b, ..., a]``) through each strongly connected group of more than one module
    (Tarjan's algorithm, iterative), shortest found by breadth-first search from its first member."""
    index, low, stack, on_stack, groups = {}, {}, [], set(), []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    group = set()
                    while True:
                        top = stack.pop()
                        on_stack.discard(top)
                        group.add(top)
                        if top == node:
                            break
                    if len(group) > 1:
                        groups.append(group)
            elif child not in index:
                index[child] = low[child] = len(index)
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph.get(child, {})))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    cycles = []
    for group in groups:
        first = min(group)
        parent, frontier = {first: None}, [first]
        while frontier and first not in [c for n in frontier for c in graph[n]]:
            nxt = []
            for n in frontier:
                for c in sorted(graph[n]):
                    if c in group and c not in parent:
                        parent[c] = n
                        nxt.append(c)
            frontier = nxt
        last = next(n for n in frontier if first in graph[n])
        path = [last]
        while parent[path[-1]] is not None:
            path.append(parent[path[-1]])
        cycles.append([first] + path[::-1][1:] + [first] if path[-1] == first else path[::-1] + [first])
    return cycles


def _describe(cycle, graph):
    return " -> ".join(f"{a} (line {graph[a][b]})" for a, b in zip(cycle, cycle[1:])) + f" -> {cycle[-1]}"


def test_no_import_circles_between_files():
    graph = import_graph(ROOT)
    assert len(graph) > 100
    cycles = import_cycles(graph)
    assert cycles == [], "import circles:\n" + "\n".join(_describe(c, graph) for c in cycles)


def test_the_cycle_checker_sees_lazy_relative_and_submodule_imports(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.sub import b\n")                    # submodule by name
    (pkg / "sub" / "b.py").write_text("def f():\n    from ..c import g\n")  # lazy and relative
    (pkg / "c.py").write_text("import pkg.a as a\ndef g():\n    pass\n")
    (pkg / "d.py").write_text("from pkg import sub\n")                       # the package's __init__
    graph = import_graph(tmp_path, ("pkg",))
    assert graph["pkg.a"] == {"pkg.sub.b": 1} and graph["pkg.sub.b"] == {"pkg.c": 2}
    assert graph["pkg.d"] == {"pkg.sub": 1}
    assert import_cycles(graph) == [["pkg.a", "pkg.sub.b", "pkg.c", "pkg.a"]]
    (pkg / "c.py").write_text("def g():\n    pass\n")
    assert import_cycles(import_graph(tmp_path, ("pkg",))) == []


# --- No module reads another's _private names -----------------------------------------------------
# A ``_name`` is private to the file that defines it (``def _name``, ``class _Name``, an assignment to
# ``_name``, ``self._name`` or ``cls._name``, a keyword ``_name=``). Flagged elsewhere: ``from x import
# _name`` of a project module, ``module._name`` on an imported project module, ``obj._name`` (read or
# written, or by ``getattr``/``setattr``/``hasattr`` with a literal name) where ``obj`` is not
# ``self``/``cls``/``super()``. Dunders are public. Each entry below says why it stays.
PRIVATE_ALLOWED = {
    # pymavlink's MAVLink_unknown leaves its header empty and has no public setter; the receive path
    # fills it from the frame as pymavlink's own decode() does for known messages (third-party internals)
    "companion/mavlink/transport_rx.py:_header": "pymavlink MAVLink_message._header, no public setter",
}
_ACCESSORS = ("getattr", "setattr", "hasattr", "delattr")


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _own_private_names(tree) -> set[str]:
    """The private names this file defines itself."""
    own = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            own.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            own.add(node.id)
        elif (isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)
              and isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
            own.add(node.attr)
        elif isinstance(node, ast.keyword) and node.arg:
            own.add(node.arg)
        elif isinstance(node, ast.arg):
            own.add(node.arg)
    return {n for n in own if _private(n)}


def private_reads(root: Path, packages=GRAPH_PACKAGES) -> list[tuple[str, str, int, str]]:
    """(file relative to root, private name, line, what) of every read of another module's private name."""
    mods = _modules_of(root, packages)
    found = []
    for name, path in mods.items():
        rel = path.relative_to(root).as_posix()
        tree = _parse(path)
        own = _own_private_names(tree)
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        project_modules, other_modules = {}, set()      # local name -> imported project module; the rest
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    local = a.asname or a.name.split(".")[0]
                    if a.name.split(".")[0] in packages:
                        project_modules[local] = a.name
                    else:
                        other_modules.add(local)
            elif isinstance(node, ast.ImportFrom):
                source = (".".join(package.split(".")[:len(package.split(".")) - (node.level - 1)]
                                   + ([node.module] if node.module else [])) if node.level else node.module or "")
                if source.split(".")[0] not in packages:
                    continue
                for a in node.names:
                    if _private(a.name):
                        found.append((rel, a.name, node.lineno, f"from {source} import {a.name}"))
                    if f"{source}.{a.name}" in mods:
                        project_modules[a.asname or a.name] = f"{source}.{a.name}"
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and _private(node.attr) and node.attr not in own:
                base = node.value
                if isinstance(base, ast.Name) and (base.id in ("self", "cls") or base.id in other_modules):
                    continue                  # its own, or a third-party module's (not ours to seam)
                if isinstance(base, ast.Call) and isinstance(base.func, ast.Name) and base.func.id == "super":
                    continue
                what = (f"module {project_modules[base.id]}" if isinstance(base, ast.Name)
                        and base.id in project_modules else "object")
                found.append((rel, node.attr, node.lineno, f"{what}: {ast.unparse(node)}"))
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _ACCESSORS
                  and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant)
                  and isinstance(node.args[1].value, str) and _private(node.args[1].value)
                  and node.args[1].value not in own
                  and not (isinstance(node.args[0], ast.Name) and node.args[0].id in ("self", "cls"))):
                found.append((rel, node.args[1].value, node.lineno, f"object: {ast.unparse(node)}"))
    return found


def _allowed(rel: str, attr: str) -> bool:
    return f"{rel}:{attr}" in PRIVATE_ALLOWED or f"{rel}:*" in PRIVATE_ALLOWED


def test_no_module_reads_another_modules_private_names():
    found = private_reads(ROOT)
    bad = [f"{rel}:{line}: {what}" for rel, attr, line, what in found if not _allowed(rel, attr)]
    assert bad == [], "private names read from outside their module (add a public seam):\n" + "\n".join(bad)


def test_the_private_allow_list_is_short_and_every_entry_is_still_needed():
    assert len(PRIVATE_ALLOWED) <= 12
    reads = private_reads(ROOT)
    used = {f"{rel}:{attr}" for rel, attr, _, _ in reads} | {f"{rel}:*" for rel, _, _, _ in reads}
    assert sorted(set(PRIVATE_ALLOWED) - used) == []
    assert all(PRIVATE_ALLOWED.values())


def test_the_private_checker_sees_imports_modules_objects_and_getattr(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("_secret = 1\nclass A:\n    def __init__(self):\n        self._x = 1\n"
                              "    def same(self, other):\n        return other._x\n")   # its own name: fine
    (pkg / "b.py").write_text("from pkg.a import _secret\nfrom pkg import a\nimport os\n"
                              "def f(obj):\n    obj._x = a._secret\n    os._exit\n"
                              "    return getattr(obj, '_y'), obj.__class__, super()._z\n")
    found = sorted((rel, attr, line) for rel, attr, line, _ in private_reads(tmp_path, ("pkg",)))
    assert found == [("pkg/b.py", "_secret", 1), ("pkg/b.py", "_secret", 5), ("pkg/b.py", "_x", 5),
                     ("pkg/b.py", "_y", 7)]


# --- The vehicle's handlers see it through VehicleContext ---------------------------------------
HANDLERS = ("sim_bridge/vehicle/commands.py", "sim_bridge/vehicle/services.py", "sim_bridge/vehicle/telemetry.py")


def _context_members() -> set[str]:
    tree = ast.parse((ROOT / "sim_bridge/vehicle/context.py").read_text())
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "VehicleContext")
    return {n.target.id for n in cls.body if isinstance(n, ast.AnnAssign)} | {
        n.name for n in cls.body if isinstance(n, ast.FunctionDef)}


def _vehicle_uses(path: Path) -> set[str]:
    """Attributes read on the vehicle: ``v.X``, ``vehicle.X``, ``self.v.X``."""
    used = set()
    for node in ast.walk(_parse(path)):
        if isinstance(node, ast.Attribute):
            b = node.value
            if (isinstance(b, ast.Name) and b.id in ("v", "vehicle")) or (
                    isinstance(b, ast.Attribute) and b.attr == "v" and isinstance(b.value, ast.Name)
                    and b.value.id == "self"):
                used.add(node.attr)
    return used


def test_the_vehicle_handlers_use_exactly_the_vehicle_context():
    """commands / services / telemetry never import sim_bridge.vehicle.vehicle; VehicleContext lists exactly
    what they use of it, and SimVehicle has all of it."""
    used = set().union(*(_vehicle_uses(ROOT / f) for f in HANDLERS))
    assert used == _context_members()
    graph = import_graph(ROOT)
    assert all("sim_bridge.vehicle.vehicle" not in graph[f[:-3].replace("/", ".")] for f in HANDLERS)
    from sim_bridge.vehicle.vehicle import SimVehicle
    v = SimVehicle()
    assert [m for m in sorted(used) if not hasattr(v, m)] == []


# ------------------------------------------------------------------ sources, not our tracker
#: a number on our own issue tracker (the word, a space, an optional "#", digits): a reader of the code or the docs
#: cannot follow it; say what the thing is, or cite the thesis (chapter, equation), PX4 (module, parameter) or
#: a paper. An upstream citation such as ``PX4-Autopilot#12345`` does not match.
_TRACKER = re.compile(r"\b[Ii]ssues? #?\d+\b")


def _tracker_citations(paths) -> list[str]:
    return [f"{p.relative_to(ROOT) if p.is_relative_to(ROOT) else p}:{n}: {line.strip()[:100]}"
            for p in paths for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
            if _TRACKER.search(line)]


def test_code_and_docs_cite_sources_not_our_tracker():
    paths = [p for d in ("companion", "sim_bridge", "calibration", "tools", "tests")
             for p in sorted((ROOT / d).rglob("*.py"))]
    paths += [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    bad = _tracker_citations(paths)
    assert not bad, "tracker numbers instead of sources:\n" + "\n".join(bad)


def test_the_tracker_checker_sees_numbers_not_upstream_citations(tmp_path):
    f = tmp_path / "m.py"
    word = "iss" + "ue"      # spelled apart so that this file passes its own check
    f.write_text(f"# {word} 27: x\n# ({word.title()} #19)\n# {word}s 13 and 14\n# PX4-Autopilot#12345\n"
                 f"# the {word}'s bound\n# tissue 5\n", encoding="utf-8")
    assert [b.split(":")[1] for b in _tracker_citations([f])] == ["1", "2", "3"]


# --- sim_bridge: one folder per role, on floors --------------------------------------------------
#: a folder imports only folders on lower floors (and itself): the plant below the camera, below the
#: vehicle and PX4's simulator, below the in-process simulation (whose stop is PX4's HOLD brake), below
#: the runners that compose them (hitl, sweep)
SIM_BRIDGE_FLOORS = {"plant": 0, "camera": 1, "vehicle": 2, "px4_sim": 2, "sim": 3, "hitl": 4, "sweep": 4}


def test_sim_bridge_is_one_folder_per_role_each_with_a_readme():
    base = ROOT / "sim_bridge"
    loose = sorted(p.name for p in base.glob("*.py") if p.name != "__init__.py")
    assert loose == [], f"modules outside a role folder: {loose}"
    folders = {p.name for p in base.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert folders == set(SIM_BRIDGE_FLOORS)
    for name in folders:
        assert (base / name / "README.md").read_text().startswith(f"# sim_bridge/{name}"), name


def test_sim_bridge_folders_import_only_downwards():
    graph = import_graph(ROOT)
    bad = []
    for src, targets in graph.items():
        if not src.startswith("sim_bridge."):
            continue
        role = src.split(".")[1]
        for dst in targets:
            if not dst.startswith("sim_bridge.") or dst == "sim_bridge":
                continue
            other = dst.split(".")[1]
            if other != role and SIM_BRIDGE_FLOORS[other] >= SIM_BRIDGE_FLOORS[role]:
                bad.append(f"{src} -> {dst}")
    assert bad == [], "\n".join(bad)


def test_tests_share_helpers_through_support_not_through_each_other():
    """A test module imports no other test module (nor conftest): what tests share lives in tests/support."""
    bad = []
    for f in sorted((ROOT / "tests").rglob("*.py")):
        for node in ast.walk(_parse(f)):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                    [node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
            bad += [f"{f.relative_to(ROOT)}:{node.lineno}: {m}" for m in mods
                    if m.split(".")[0].startswith("test_") or m.split(".")[0] == "conftest"]
    assert bad == [], "\n".join(bad)
