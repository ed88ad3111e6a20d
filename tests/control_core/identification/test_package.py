"""The identification package: every public name loads, and only when it is used."""

from __future__ import annotations

import subprocess
import sys

import control_core.identification as identification
from tests.support import REPO_ROOT


def test_every_public_name_loads_from_its_module() -> None:
    assert sorted(identification.__all__) == sorted(identification._WHERE)
    for name in identification.__all__:
        assert getattr(identification, name) is not None


def test_a_server_start_does_not_load_the_fitting_libraries() -> None:
    code = "import sys, server.app; print(sorted(m for m in ('scipy.optimize', 'scipy.signal') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
