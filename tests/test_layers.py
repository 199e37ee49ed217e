"""The import graph of the four packages points one way (README, Layout).

Read with ``ast`` from the source files, imports inside functions included (a lazy
import is still a dependency):

- fleet (the pure core) imports none of basestation, robot_agent, tools;
- basestation and robot_agent (the processes) import fleet and nothing above, nor each other;
- tools (the offline tools and the command line, tools.cli) may import all of them;
- a ``__main__`` module is an entry point: nothing imports it, it may import anything;
- no module imports a private name (or module) of another package;
- no import cycle between modules.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# The import name of each folder (pyproject.toml's package-dir).
FOLDERS = {"fleet": "fleet", "fleet_basestation": "basestation", "fleet_robot_agent": "robot_agent", "fleet_tools": "tools"}
PACKAGES = tuple(FOLDERS)
# What each package may import besides itself.
ALLOWED = {
    "fleet": set(),
    "fleet_basestation": {"fleet"},
    "fleet_robot_agent": {"fleet"},
    "fleet_tools": {"fleet", "fleet_basestation", "fleet_robot_agent"},
}


def _module_name(pkg: str, path: Path) -> str:
    parts = [pkg, *path.relative_to(ROOT / FOLDERS[pkg]).with_suffix("").parts]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {_module_name(pkg, p): p for pkg in PACKAGES for p in sorted((ROOT / FOLDERS[pkg]).rglob("*.py"))}


def _resolve(module: str, is_package: bool, level: int, target: str | None) -> str:
    if level == 0:
        return target or ""
    base = module.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def imports(mods: dict[str, Path]) -> list[tuple[str, str, str | None, int]]:
    """(importer, imported module, imported name or None, line) for every import of a package module."""
    out = []
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(), str(path))
        is_package = path.name == "__init__.py"
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    out.append((mod, alias.name, None, node.lineno))
            elif isinstance(node, ast.ImportFrom):
                target = _resolve(mod, is_package, node.level, node.module)
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    if sub in mods:  # ``from pkg import submodule``
                        out.append((mod, sub, None, node.lineno))
                    else:
                        out.append((mod, target, alias.name, node.lineno))
    return [i for i in out if i[1].split(".")[0] in PACKAGES]


MODS = modules()
IMPORTS = imports(MODS)


def _where(importer: str, line: int) -> str:
    return f"{MODS[importer].relative_to(ROOT)}:{line}"


def test_the_graph_is_read():
    """The walk sees the imports the layers are made of (a broken walk would pass every rule)."""
    assert {"fleet.scenario", "fleet_basestation.node", "fleet_robot_agent.node", "fleet_tools.cli"} <= set(MODS)
    edges = {(a, b) for a, b, _, _ in IMPORTS}
    assert ("fleet_tools.cli", "fleet_basestation.launch") in edges
    assert ("fleet_basestation.rounds", "fleet.planning") in edges  # (the base station plans in its rounds part)
    assert ("fleet.planning.common", "fleet.fmm") in edges  # relative, two levels


def test_layers_point_down():
    bad = []
    for importer, imported, _, line in IMPORTS:
        if importer.rsplit(".", 1)[-1] == "__main__":
            continue  # entry points
        src, dst = importer.split(".")[0], imported.split(".")[0]
        if src != dst and dst not in ALLOWED[src]:
            bad.append(f"{_where(importer, line)}: {importer} imports {imported} ({src} must not import {dst})")
    assert not bad, "upward imports:\n" + "\n".join(dict.fromkeys(bad))


def test_nothing_imports_an_entry_point():
    bad = [f"{_where(a, line)}: {a} imports {b}" for a, b, _, line in IMPORTS if b.rsplit(".", 1)[-1] == "__main__"]
    assert not bad, "\n".join(bad)


def _private(dotted: str) -> bool:
    return any(p.startswith("_") and not p.startswith("__") for p in dotted.split("."))


def test_no_private_cross_package_imports():
    bad = []
    for importer, imported, name, line in IMPORTS:
        if importer.split(".")[0] == imported.split(".")[0]:
            continue
        if _private(imported) or (name is not None and _private(name)):
            what = f"{imported}.{name}" if name else imported
            bad.append(f"{_where(importer, line)}: {importer} imports the private {what}")
    assert not bad, "private names across packages:\n" + "\n".join(bad)


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def _edges() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for importer, imported, _, _ in IMPORTS:
        if imported in MODS and imported != importer:
            edges.setdefault(importer, set()).add(imported)
    return edges


def test_no_import_cycles():
    cycles = _cycles(_edges())
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


@pytest.mark.parametrize("edges, expect", [
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, [["a", "b", "c"]]),
    ({"a": {"b"}, "b": {"c"}}, []),
])
def test_the_cycle_finder_finds_cycles(edges, expect):
    assert _cycles(edges) == expect


# Issue 24's limits on the product's code: a class over 250 lines or a function over 80
# reads as one block (the four packages; tests, harness and bench are not the product).
MAX_CLASS, MAX_FUNCTION = 250, 80


def _long_definitions(tree: ast.AST, where: str) -> list[str]:
    out = []
    for node in ast.walk(tree):
        limit = MAX_CLASS if isinstance(node, ast.ClassDef) else MAX_FUNCTION if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) else None
        if limit is not None and node.end_lineno - node.lineno + 1 > limit:
            out.append(f"{where}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines, limit {limit})")
    return out


def test_no_class_over_250_lines_and_no_function_over_80():
    long = []
    for folder in FOLDERS.values():
        for path in sorted((ROOT / folder).rglob("*.py")):
            long += _long_definitions(ast.parse(path.read_text()), str(path.relative_to(ROOT)))
    assert not long, "\n".join(long)


def test_the_length_check_sees_a_long_class_and_function():
    body = "\n".join(f"        x{i} = {i}" for i in range(MAX_FUNCTION))
    src = f"class A:\n    def f(self):\n{body}\n" + "".join(f"    def g{i}(self):\n        pass\n" for i in range(90))
    found = _long_definitions(ast.parse(src), "t.py")
    assert [f.split()[1] for f in found] == ["A", "f"], found


def test_a_robot_process_imports_no_other_command():
    """``python -m fleet_robot_agent`` imports ``fleet_tools.cli_robot``, not the whole
    command line: the planners' commands, the experiment runner and the offline tools
    would cost every robot process of a mission 0.15 s of CPU at start-up, and PyYAML
    (the robot reads no file) 30 ms."""
    code = ("import sys, fleet_tools.cli_robot; heavy = ('fleet_tools.cli', 'fleet.experiment', 'fleet.generate', 'fleet_tools.cli_logs', "
            "'fleet_tools.cli_fit', 'fleet_basestation.run', 'yaml'); print([m for m in heavy if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout
    rb = subprocess.run([sys.executable, "-m", "fleet_robot_agent", "--help"], capture_output=True, text=True, timeout=60)
    assert rb.returncode == 0 and rb.stdout.startswith("usage: fleet robot "), rb.stdout[:200] + rb.stderr


def test_preload_imports_what_the_planners_import_on_first_use():
    """fleet.planning keeps scipy's assignment, image and graph modules out of its
    imports (a robot agent and ``fleet --help`` do not pay them); preload, which a base
    station runs while its robots join, imports them, and they are what a plan needs."""
    mods = "('scipy.optimize', 'scipy.ndimage', 'scipy.sparse.csgraph')"
    code = (f"import sys, fleet.planning as P; a = [m for m in {mods} if m in sys.modules]; P.preload(); "
            f"b = [m for m in {mods} if m in sys.modules]; "
            "from fleet.generate import random_office; from fleet.mission import problem_of; from fleet.scenario import build_grid; "
            "s = random_office(4, 1); before = set(sys.modules); P.plan(problem_of(s, build_grid(s.map)), 'dpa-fmm'); "
            "print(a, len(b), sorted(m for m in set(sys.modules) - before if m.startswith('scipy')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[] 3 []", out.stdout  # none before; all three after; a plan imports no more of scipy
