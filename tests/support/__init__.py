"""What the tests share besides fixtures: helpers and the repository's root (with the benchmarks: :mod:`testbed`)."""

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
"""The repository's top folder (where ``pyproject.toml`` is)."""
