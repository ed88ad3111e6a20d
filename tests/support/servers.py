"""Running ``orthosis serve`` as a process of its own in tests (loopback, a free port)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import httpx

from server.testing import free_port
from tests.support import REPO_ROOT


def clean_env(**extra: str) -> dict[str, str]:
    """The environment without ``ORTHOSIS_*`` settings, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("ORTHOSIS_")}
    env.update(extra)
    return env


def serve_command(db: Path, port: int, *extra: str) -> list[str]:
    """``python -m orthosis serve`` on ``port`` with ``db``, no 3D view."""
    return [sys.executable, "-m", "orthosis", "serve", "--port", str(port), "--db", str(db), "--no-viewer", *extra]


def start_server(
    db: Path, *extra: str, port: int | None = None, new_session: bool = False
) -> tuple[subprocess.Popen[str], str]:
    """Start a server process and wait until it answers; the process and its URL."""
    port = port or free_port()
    proc = subprocess.Popen(
        serve_command(db, port, *extra),
        cwd=REPO_ROOT,
        env=clean_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=new_session,
    )
    url = f"http://127.0.0.1:{port}"
    wait_healthy(proc, url)
    return proc, url


def wait_healthy(proc: subprocess.Popen[str], url: str, timeout_s: float = 30.0) -> None:
    """Wait until ``url``'s health answers (fails when the process exits first)."""
    deadline = time.monotonic() + timeout_s
    while True:
        if proc.poll() is not None:
            raise AssertionError(f"the server exited with {proc.returncode}: {proc.communicate()[0]}")
        try:
            if httpx.get(url + "/api/health", timeout=1).status_code == 200:
                return
        except httpx.TransportError:
            pass
        if time.monotonic() > deadline:
            raise AssertionError("the server did not start in time")
        time.sleep(0.1)


def run_server_expecting_refusal(db: Path, *extra: str, port: int | None = None) -> subprocess.CompletedProcess[str]:
    """Run a server that should refuse to start; its completed process."""
    command = serve_command(db, port or free_port(), *extra)
    return subprocess.run(command, cwd=REPO_ROOT, env=clean_env(), capture_output=True, text=True, timeout=60)


def stop(proc: subprocess.Popen[str]) -> str:
    """Terminate a server process (SIGTERM) and return its output."""
    if proc.poll() is None:
        proc.terminate()
    try:
        out, _ = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out
