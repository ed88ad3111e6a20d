"""The import graph of the source tree: layers that import one way, and no cycle between files.

Every ``import`` counts, at module level, inside functions and under ``TYPE_CHECKING``
alike: an import inside a function hides a cycle from the interpreter, not from a reader.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

from tests.support import REPO_ROOT

ALLOWED = {
    "control_core": set(),
    "sessions": {"control_core"},
    "paper": {"control_core"},
    "sweeps": {"control_core", "paper", "sessions"},
    "server": {"control_core", "sessions", "paper", "sweeps"},
    "orthosis": {"control_core", "sessions", "paper", "sweeps", "server"},
    "testbed": {"control_core", "sessions", "paper", "sweeps", "server"},
}
"""Top-level package -> the project's packages it may import (the layers: core <- sessions <- server <- apps)."""

NEVER_EACH_OTHER = ("tests", "benchmarks")
"""Tests and benchmarks share :mod:`testbed`, never each other's modules."""

TOP_LEVEL = (*ALLOWED, *NEVER_EACH_OTHER)

NOT_BELOW = {"sessions.storage": "sessions.clinic"}
"""Inside a package: storage (SQL, layout, migrations, the merge of shared records) knows nothing of the clinic."""


def _modules() -> dict[str, Path]:
    found = {}
    for top in TOP_LEVEL:
        for path in (REPO_ROOT / top).rglob("*.py"):
            parts = list(path.relative_to(REPO_ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _imported(module: str, path: Path, modules: dict[str, Path]) -> Iterator[str]:
    """The project's modules that ``module`` imports (the longest known prefix of each name)."""

    def known(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        for name in names:
            target = known(name)
            if target is not None and target != module:
                yield target


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {m: set(_imported(m, p, modules)) for m, p in modules.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_each_layer_imports_only_the_layers_below_it() -> None:
    wrong = [
        f"{m} imports {t}"
        for m, targets in _graph().items()
        for t in sorted(targets)
        if m.split(".")[0] in ALLOWED
        and t.split(".")[0] != m.split(".")[0]
        and t.split(".")[0] not in ALLOWED[m.split(".")[0]]
    ]
    assert wrong == []


def test_storage_imports_nothing_of_the_clinic() -> None:
    wrong = [
        f"{m} imports {t}"
        for m, targets in _graph().items()
        for low, high in NOT_BELOW.items()
        if m == low or m.startswith(low + ".")
        for t in sorted(targets)
        if t == high or t.startswith(high + ".")
    ]
    assert wrong == []


def test_tests_and_benchmarks_do_not_import_each_other() -> None:
    tests, benchmarks = NEVER_EACH_OTHER
    wrong = [
        f"{m} imports {t}"
        for m, targets in _graph().items()
        for t in sorted(targets)
        if {m.split(".")[0], t.split(".")[0]} == {tests, benchmarks}
    ]
    assert wrong == []


def test_no_import_cycle_between_files() -> None:
    assert _cycles(_graph()) == []


def test_the_graph_sees_imports_inside_functions_and_relative_ones() -> None:
    """The checks above can fail: a known import in a function and a known cycle are found."""
    graph = _graph()
    assert "sweeps.runner" in graph["sweeps"]  # under TYPE_CHECKING and through __getattr__'s table
    assert "sweeps.analysis" in graph["sweeps.runner"]  # inside a function
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
