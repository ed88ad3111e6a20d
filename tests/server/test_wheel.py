"""The wheel is the product: built, installed into a fresh venv, it serves the therapist's page.

The wheel is built from this tree and installed (without dependencies) into a new
virtual environment; that environment borrows the dependencies already installed for
the tests through a ``.pth`` line, which adds their folder to ``sys.path`` but runs none
of its ``.pth`` hooks (so the editable install of this tree is not seen). The installed
``orthosis serve`` then runs from a folder outside the tree.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import sysconfig
import time
import zipfile
from pathlib import Path

import httpx
import pytest

from testbed.servers import free_port
from tests.support import REPO_ROOT

SOURCE_PACKAGES = ("control_core", "orthosis", "paper", "server", "sessions", "sweeps")


def _source_packages() -> set[str]:
    found = set()
    for top in SOURCE_PACKAGES:
        for init in (REPO_ROOT / top).rglob("__init__.py"):
            found.add(".".join(init.parent.relative_to(REPO_ROOT).parts))
    return found


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # Built from a copy, so that the build leaves nothing in the tree.
    source = tmp_path_factory.mktemp("source") / "tree"
    skip = shutil.ignore_patterns(
        ".git", ".venv", ".uv-tool", "build", "out", "test-output", "*.egg-info", ".*_cache", "__pycache__"
    )
    shutil.copytree(REPO_ROOT, source, ignore=skip)
    out = tmp_path_factory.mktemp("wheel")
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), "."]
    subprocess.run(cmd, cwd=source, check=True, capture_output=True, timeout=300)
    (built,) = out.glob("knee_orthosis-*.whl")
    return built


def test_the_wheel_holds_every_package_and_the_page(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    packages = {str(Path(n).parent).replace("/", ".") for n in names if n.endswith("/__init__.py")}
    assert _source_packages() <= packages, sorted(_source_packages() - packages)
    for page in ("index.html", "app.js", "style.css"):
        assert f"server/web/{page}" in names
    assert not [n for n in names if n.split("/")[0] in ("testbed", "tests", "benchmarks")]


def test_installed_wheel_serves_the_page(wheel: Path, tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    install = [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)]
    subprocess.run(install, check=True, capture_output=True, timeout=300)
    site = Path(
        subprocess.check_output([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"])
        .decode()
        .strip()
    )
    (site / "borrowed_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("ORTHOSIS_", "PYTHON"))}
    where = subprocess.check_output([str(python), "-c", "import server; print(server.__file__)"], cwd=tmp_path, env=env)
    assert Path(where.decode().strip()).is_relative_to(venv)
    port = free_port()
    cmd = [str(venv / "bin" / "orthosis"), "serve", "--port", str(port), "--db", str(tmp_path / "db.sqlite3")]
    proc = subprocess.Popen(
        [*cmd, "--no-viewer"], cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    try:
        page = _get_when_up(f"http://127.0.0.1:{port}/", proc)
        assert page.status_code == 200
        assert "E-STOP" in page.text
        assert httpx.get(f"http://127.0.0.1:{port}/app.js", timeout=5).status_code == 200
    finally:
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out.decode(errors="replace")


def _get_when_up(url: str, proc: subprocess.Popen[bytes], timeout_s: float = 60.0) -> httpx.Response:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            out = proc.stdout.read().decode(errors="replace") if proc.stdout else ""
            raise AssertionError(f"orthosis serve exited with {proc.returncode}: {out}")
        try:
            return httpx.get(url, timeout=2)
        except httpx.TransportError:
            time.sleep(0.2)
    raise AssertionError("orthosis serve did not answer in time")
