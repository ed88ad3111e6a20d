"""Sizes a reader can hold: no source file over 400 lines, no function over 60.

A function's length is counted without its docstring. The few longer ones are named
below with the reason they stay whole; a new one fails here until it is split or named.
"""

from __future__ import annotations

import ast
from pathlib import Path

from tests.support import REPO_ROOT
from tests.test_import_graph import ALLOWED

PACKAGES = (*ALLOWED, "benchmarks")
"""The project's packages (as the import graph knows them) and the benchmarks."""
MAX_FILE_LINES = 400
MAX_FUNCTION_LINES = 60

LONG_FUNCTIONS = {
    "control_core/actuators/can/driver.py::__init__": "a constructor of twenty keyword options, each stored",
    "control_core/actuators/can/emulator.py::__init__": "a constructor of eighteen keyword options, checked, stored",
    "control_core/batch/np_kernel.py::run": "the batch simulator's tick, step by step in the order of "
    "control_core.simulate.simulate, to be read beside it",
    "paper/csv_kernel.py::_value": "a number's CSV text in one numba-compiled function (called once per value)",
    "server/app.py::create_app": "the app's wiring, one statement per part, in the order they depend on each other",
    "server/http/connections.py::guarded_http_protocol": "a protocol class made per server (its bookkeeping is that "
    "server's); each of its methods is short",
    "orthosis/commands/serve.py::add_server_options": "the serve command's options, one declaration each",
    "benchmarks/clinic.py::main": "a benchmark's script: its phases in order, printing as they go",
    "benchmarks/loop_external_load.py::main": "a benchmark's script: its loads in order, printing as they go",
}
"""Functions over the limit, by ``file::name``, and why each stays whole."""


def _sources() -> list[Path]:
    return sorted(p for top in PACKAGES for p in (REPO_ROOT / top).rglob("*.py"))


def _code_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    lines = (node.end_lineno or node.lineno) - node.lineno + 1
    first = node.body[0]
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
        lines -= (first.end_lineno or first.lineno) - first.lineno + 1
    return lines


def _long_functions() -> dict[str, int]:
    found = {}
    for path in _sources():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and _code_lines(node) > MAX_FUNCTION_LINES:
                found[f"{path.relative_to(REPO_ROOT).as_posix()}::{node.name}"] = _code_lines(node)
    return found


def test_no_source_file_is_over_400_lines() -> None:
    long = {
        p.relative_to(REPO_ROOT).as_posix(): n
        for p in _sources()
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_FILE_LINES
    }
    assert long == {}, f"split these files: {long}"


def test_no_function_is_over_60_lines_unless_named_with_its_reason() -> None:
    found = _long_functions()
    unnamed = {name: n for name, n in found.items() if name not in LONG_FUNCTIONS}
    assert unnamed == {}, f"split these functions (or name them in LONG_FUNCTIONS with the reason): {unnamed}"
    gone = sorted(set(LONG_FUNCTIONS) - set(found))
    assert gone == [], f"these are no longer over {MAX_FUNCTION_LINES} lines: take them out of LONG_FUNCTIONS: {gone}"
