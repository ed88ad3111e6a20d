"""The list of third-party software (SOUP), generated from uv.lock.

Every package of the lock, with its exact version, its licence (from the installed
package's metadata: ``License-Expression``, else ``License``, else its classifiers) and
what the project uses it for: the direct dependencies say it in words (``PURPOSES``),
the others name the locked packages that need them. Which install brings it in
(default, an extra, or the development tools) comes from the lock's graph.

    python .ci/third_party.py --write docs/third-party.md   # rewrite the list
    python .ci/third_party.py --check docs/third-party.md   # exit 1 when it is stale

Run it with the development install (``make third-party``): the licences are read from
the installed packages.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from collections import defaultdict
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROJECT = "knee-orthosis"

PURPOSES = {
    "numpy": "arrays of samples and parameters everywhere (control core, storage, analysis)",
    "python-can": "the CAN bus to the AK-series motor, and the virtual bus of the emulated motor",
    "fastapi": "the REST API and the page's server",
    "uvicorn": "the HTTP server that runs the FastAPI app",
    "viser": "the live 3D view of the leg",
    "httpx": "HTTP client of the CLI, the relay to the 3D view, the tests and the benchmarks",
    "websockets": "the telemetry WebSocket and the relay to the 3D view",
    "pydantic": "request and response schemas",
    "matplotlib": "PDF reports and figures",
    "plotly": "the page's interactive plots (its JavaScript bundle)",
    "psycopg": "the clinic's PostgreSQL database (extra `clinic`)",
    "scipy": "fitting the leg's model in identification, and the sweep's statistics",
    "numba": "the sweeps' batch simulator and the identification's model simulation (extras `sweep`, `identify`)",
    "pyarrow": "the sweeps' Parquet datasets (extra `sweep`)",
    "dask": "running sweeps on a cluster (extra `sweep`)",
    "distributed": "the Dask cluster's scheduler and workers (extra `sweep`)",
    "salib": "Sobol sensitivity indices of the sweeps (extra `sweep`)",
    "rich": "the sweep command's progress display (extra `sweep`)",
    "pytest": "the test runner (development)",
    "pytest-timeout": "a time limit per test (development)",
    "pytest-xdist": "tests in parallel processes (development)",
    "hypothesis": "property-based tests (development)",
    "playwright": "drives Debian's chromium in the browser tests (development)",
    "ruff": "lint and format checks (development)",
    "mypy": "type checks (development)",
    "wheel": "building the wheel in the packaging test (development)",
    "schemathesis": "fuzzing the API from its OpenAPI document (development)",
    "pypdf": "reading the PDF reports in tests (development)",
    "pypdfium2": "rendering the PDF reports to pixels in tests (development)",
}


VENDORED = [
    (
        "`tests/browser/vendor/axe.min.js` (npm `axe-core`)",
        "4.14.1",
        "MPL-2.0",
        "the accessibility checks of every page (injected by tests/browser/test_accessibility.py)",
    ),
]
"""Third-party files kept in the repository itself, outside the lock."""


def normalise(name: str) -> str:
    return name.lower().replace("_", "-").replace(".", "-")


def licence_of(name: str, version: str) -> str:
    """The installed package's licence, or why it is unknown."""
    try:
        meta = metadata.metadata(name)
    except metadata.PackageNotFoundError:
        return "(not installed here)"
    if meta.get("Version") != version:
        return f"(installed {meta.get('Version')}, not the locked version)"
    expression = meta.get("License-Expression")
    if expression:
        return expression.strip()
    text = (meta.get("License") or "").strip()
    if text and "\n" not in text and len(text) <= 60:
        return text
    classifiers = [c.split("::")[-1].strip() for c in meta.get_all("Classifier") or [] if c.startswith("License ::")]
    classifiers = [c for c in classifiers if c not in ("OSI Approved",)]
    if classifiers:
        return ", ".join(classifiers)
    if text:
        return text.splitlines()[0].strip()[:60]
    return "(not stated in its metadata)"


def graph(lock: dict[str, object]) -> tuple[dict[str, str], dict[str, set[str]], dict[str, set[str]]]:
    """Versions, direct needs (name -> needed names) and the project's own needs per install."""
    versions: dict[str, str] = {}
    needs: dict[str, set[str]] = defaultdict(set)
    roots: dict[str, set[str]] = defaultdict(set)
    packages = lock["package"]
    assert isinstance(packages, list)
    for package in packages:
        name = normalise(package["name"])
        if name == PROJECT:
            for dep in package.get("dependencies", []):
                roots["default"].add(normalise(dep["name"]))
            for extra, deps in package.get("optional-dependencies", {}).items():
                for dep in deps:
                    roots[extra].add(normalise(dep["name"]))
            continue
        versions[name] = package["version"]
        for dep in package.get("dependencies", []):
            needs[name].add(normalise(dep["name"]))
        for deps in package.get("optional-dependencies", {}).values():
            for dep in deps:
                needs[name].add(normalise(dep["name"]))
    return versions, needs, roots


def reachable(start: set[str], needs: dict[str, set[str]]) -> set[str]:
    seen: set[str] = set()
    todo = list(start)
    while todo:
        name = todo.pop()
        if name in seen or name == PROJECT:
            continue
        seen.add(name)
        todo.extend(needs.get(name, ()))
    return seen


def render(lock_path: Path) -> str:
    lock = tomllib.loads(lock_path.read_text())
    versions, needs, roots = graph(lock)
    default = reachable(roots["default"], needs)
    install_of: dict[str, str] = {}
    for name in versions:
        if name in default:
            install_of[name] = "default"
    for extra in ("clinic", "identify", "sweep"):
        for name in reachable(roots.get(extra, set()), needs):
            install_of.setdefault(name, f"extra `{extra}`")
    for name in versions:
        install_of.setdefault(name, "development")
    needed_by: dict[str, set[str]] = defaultdict(set)
    for name, deps in needs.items():
        for dep in deps:
            needed_by[dep].add(name)
    lines = [
        "# Third-party software",
        "",
        "Every package the lock (`uv.lock`) installs, at its exact version: what a clinic's IT",
        "or an IEC 62304 file calls SOUP (software of unknown provenance). Generated from the",
        "lock by `make third-party` (`.ci/third_party.py`); `make check` fails when it is stale.",
        "The lock is resolved for CPython 3.11 on Linux.",
        "",
        "*Install*: `default` is what `make demo` and `pip install knee-orthosis` bring; an",
        "extra is `pip install 'knee-orthosis[extra]'`; `development` is the tools `make test`",
        "adds (`[dev]`).",
        "",
        f"{len(versions)} packages.",
        "",
        "| package | version | licence | install | used for |",
        "|---|---|---|---|---|",
    ]
    for name in sorted(versions):
        version = versions[name]
        purpose = PURPOSES.get(name)
        if purpose is None:
            users = sorted(needed_by.get(name, set()) & set(versions))
            purpose = "needed by " + ", ".join(users) if users else "needed by the project"
        licence = licence_of(name, version).replace("|", "/")
        lines.append(f"| {name} | {version} | {licence} | {install_of[name]} | {purpose} |")
    lines += [
        "",
        "## Not from the lock",
        "",
        "| file | version | licence | install | used for |",
        "|---|---|---|---|---|",
        *(
            f"| {path} | {version} | {licence} | tests only | {purpose} |"
            for path, version, licence, purpose in VENDORED
        ),
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", type=Path, help="write the list to this file")
    group.add_argument("--check", type=Path, help="exit 1 when this file is not the list of the lock")
    parser.add_argument("--lock", type=Path, default=ROOT / "uv.lock")
    args = parser.parse_args(argv)
    text = render(args.lock)
    if args.write is not None:
        args.write.write_text(text)
        return 0
    current = args.check.read_text() if args.check.exists() else ""
    if current != text:
        print(f"{args.check} is not the list of {args.lock.name}: run `make third-party`", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
