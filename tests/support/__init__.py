"""What the tests share besides fixtures: helpers, synthetic data and the repository's root."""

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
"""The repository's top folder (where ``pyproject.toml`` is)."""
