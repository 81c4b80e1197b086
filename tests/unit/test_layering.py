"""The project's structure: its layers, no import cycle, and readable sizes.

The rules are the ones docs/architecture.md states. Imports are read with ``ast`` (top-level and
function-level alike), so a rule is checked without importing anything; the last test imports
the optimizer's core for real to prove it runs without the network layer.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("mrplan", "agents", "mission", "transport", "scenarios")
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80
# where the size limits apply: the packages, the benchmarks and the test suite's validator
SIZED = (*PACKAGES, "benchmarks", "tests/validator*.py")
KERNEL_DECORATORS = {"njit", "jit"}


@dataclass(frozen=True)
class Import:
    """One import statement of a project module, resolved to the project module it names."""

    source: str
    target: str
    line: int
    type_checking: bool  # under ``if TYPE_CHECKING:``: read by type checkers, never run


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def project_modules() -> dict[str, Path]:
    """Every module of the five packages, by dotted name."""
    found: dict[str, Path] = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            found[_module_name(path)] = path
    return found


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The project module that importing ``name`` runs last: ``name`` or its longest parent."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in modules:
            return candidate
        parts.pop()
    return None


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _walk(node: ast.AST, type_checking: bool = False) -> Iterator[tuple[ast.AST, bool]]:
    """Every node below ``node``, with whether it sits under ``if TYPE_CHECKING:``."""
    for child in ast.iter_child_nodes(node):
        guarded = type_checking
        if isinstance(node, ast.If) and _is_type_checking(node.test) and child in node.body:
            guarded = True
        yield child, guarded
        yield from _walk(child, guarded)


def _targets(node: ast.Import | ast.ImportFrom, source: str, is_package: bool) -> Iterator[str]:
    """The dotted names an import statement asks for (relative imports made absolute)."""
    if isinstance(node, ast.Import):
        yield from (alias.name for alias in node.names)
        return
    base = node.module or ""
    if node.level:
        here = source.split(".") if is_package else source.split(".")[:-1]
        here = here[: len(here) - (node.level - 1)]
        base = ".".join([*here, base] if base else here)
    for alias in node.names:
        # ``from pkg import mod`` imports the module pkg.mod; ``from mod import name`` only mod
        yield f"{base}.{alias.name}"


@cache
def project_imports() -> tuple[Import, ...]:
    """Every import of a project module by a project module, function-level ones included."""
    modules = project_modules()
    found: list[Import] = []
    for source, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node, guarded in _walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            for name in _targets(node, source, path.name == "__init__.py"):
                target = _resolve(name, modules)
                if target is not None and target != source:
                    found.append(Import(source, target, node.lineno, guarded))
    return tuple(dict.fromkeys(found))  # ``from m import a, b`` is one import of m


def _where(imp: Import) -> str:
    path = project_modules()[imp.source].relative_to(ROOT)
    return f"{imp.source} imports {imp.target} ({path}:{imp.line})"


def find_cycles() -> list[list[str]]:
    """The import cycles among the project's modules, each as the path around it.

    One cycle is reported per strongly connected component (Tarjan), the shortest way round
    from its first module, so the message stays readable however tangled the component is.
    ``if TYPE_CHECKING:`` imports do not count: they never run.
    """
    graph: dict[str, set[str]] = {name: set() for name in project_modules()}
    for imp in project_imports():
        if not imp.type_checking:
            graph[imp.source].add(imp.target)
    return [_shortest_round(graph, sorted(c)) for c in _components(graph) if _cyclic(graph, c)]


def _cyclic(graph: dict[str, set[str]], component: set[str]) -> bool:
    name = next(iter(component))
    return len(component) > 1 or name in graph[name]


def _components(graph: dict[str, set[str]]) -> list[set[str]]:
    """Tarjan's strongly connected components, iteratively (no recursion limit)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    result: list[set[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = set()
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.add(member)
                        if member == node:
                            break
                    result.append(component)
            elif child not in index:
                index[child] = low[child] = len(index)
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph[child]))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return result


def _shortest_round(graph: dict[str, set[str]], component: list[str]) -> list[str]:
    """The shortest path from the component's first module back to itself (breadth first)."""
    start = component[0]
    inside = set(component)
    previous: dict[str, str] = {}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for child in sorted(graph[node] & inside):
                if child == start:
                    path = [node]
                    while path[-1] != start:
                        path.append(previous[path[-1]])
                    return [*reversed(path), start]
                if child not in previous:
                    previous[child] = node
                    following.append(child)
        frontier = following
    raise AssertionError(f"no way round {component}")


def _package(module: str) -> str:
    return "agents.search" if module.startswith("agents.search") else module.split(".")[0]


def _in(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


# which project packages each layer may import besides itself (docs/architecture.md)
LAYERS: dict[str, tuple[str, ...]] = {
    "mission": (),
    "agents.search": ("mission",),
    "transport": (),
    "scenarios": ("mission",),
    "agents": ("mission", "agents.search", "transport", "scenarios"),
}


def layer_offences(layer: str) -> list[str]:
    """The imports by ``layer`` of a project package it may not import."""
    allowed = (layer, *LAYERS[layer])
    return [_where(imp) for imp in project_imports()
            if _package(imp.source) == layer
            and not any(_in(imp.target, ok) for ok in allowed)]


def mrplan_importers() -> list[str]:
    return [_where(imp) for imp in project_imports()
            if _in(imp.target, "mrplan") and not _in(imp.source, "mrplan")]


def sized_files() -> list[Path]:
    files: list[Path] = []
    for entry in SIZED:
        path = ROOT / entry
        files.extend(sorted(path.rglob("*.py")) if path.is_dir() else sorted(ROOT.glob(entry)))
    return files


def _is_kernel(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    for decorator in node.decorator_list:
        target = decorator.func if isinstance(decorator, ast.Call) else decorator
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name in KERNEL_DECORATORS:
            return True
    return False


def long_modules() -> list[str]:
    found = []
    for path in sized_files():
        lines = len(path.read_text(encoding="utf-8").splitlines())
        if lines > MAX_MODULE_LINES:
            found.append(f"{path.relative_to(ROOT)}: {lines} lines")
    return found


def long_functions() -> list[str]:
    """Functions (methods and nested ones too) longer than the limit, ``def`` to last line."""
    found = []
    for path in sized_files():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) or _is_kernel(node):
                continue
            lines = (node.end_lineno or node.lineno) - node.lineno + 1
            if lines > MAX_FUNCTION_LINES:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {lines} lines")
    return found


def _report(what: str, offenders: list[str]) -> str:
    return f"{len(offenders)} {what}:\n  " + "\n  ".join(offenders)


# ---- the checker itself: it must see what it is meant to see -----------------------------------


def test_the_import_reader_sees_function_level_and_relative_imports():
    imports = {(i.source, i.target) for i in project_imports()}
    # agents/roster.py: ``from .search.cbm import CBMAgent`` at the top of the module
    assert ("agents.roster", "agents.search.cbm") in imports
    assert all(i.source in project_modules() and i.target in project_modules()
               for i in project_imports())


def test_a_cycle_is_found_and_reported_as_a_path():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"e"}}
    cycles = [_shortest_round(graph, sorted(c)) for c in _components(graph) if _cyclic(graph, c)]
    assert sorted(cycles) == [["a", "b", "c", "a"], ["e", "e"]]


def test_a_kernel_is_recognised_by_its_decorator():
    tree = ast.parse("@numba.njit(cache=True)\ndef k(): pass\n@jit\ndef j(): pass\ndef f(): pass\n")
    kinds = [_is_kernel(node) for node in tree.body if isinstance(node, ast.FunctionDef)]
    assert kinds == [True, True, False]


# ---- the rules ----------------------------------------------------------------------------------


def test_no_import_cycle():
    cycles = find_cycles()
    assert not cycles, _report("import cycles", [" -> ".join(c) for c in cycles])


@pytest.mark.parametrize("layer", [
    "mission",
    "agents.search",
    "transport",
    "scenarios",
    "agents",
])
def test_layer_imports_only_what_it_may(layer: str):
    offences = layer_offences(layer)
    allowed = ", ".join(LAYERS[layer]) or "no other project package"
    assert not offences, _report(f"imports by {layer} (may import {allowed})", offences)


def test_nothing_but_mrplan_imports_mrplan():
    offences = mrplan_importers()
    assert not offences, _report("imports of the mrplan facade from below it", offences)


def test_no_module_over_the_limit():
    offenders = long_modules()
    assert not offenders, _report(f"modules over {MAX_MODULE_LINES} lines", offenders)


def test_no_function_over_the_limit():
    offenders = long_functions()
    assert not offenders, _report(
        f"functions over {MAX_FUNCTION_LINES} lines (numba kernels excepted)", offenders)


def test_mission_and_search_import_without_zenoh():
    code = (
        "import sys\n"
        "import mission.problem, mission.decompose, mission.schedule, agents.search.greedy\n"
        "import mission.plan, mission.replan, mission.plots\n"
        "import agents.search, agents.search.solve, agents.search.cbm\n"
        "import scenarios, scenarios.greenhouse\n"
        "bad = [m for m in ('zenoh', 'transport', 'agents.robot', 'agents.broker') "
        "if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip() == ""


def test_test_modules_have_distinct_basenames():
    """pytest imports test modules by basename (no packages): two files of one name in
    unit/ and integration/ break the collection of the whole suite."""
    tests = Path(__file__).resolve().parents[1]
    seen: dict[str, list[str]] = {}
    for f in sorted(tests.rglob("test_*.py")):
        seen.setdefault(f.name, []).append(str(f.relative_to(tests)))
    assert {n: ps for n, ps in seen.items() if len(ps) > 1} == {}
