"""Running ``orthosis serve`` as a process of its own in tests (loopback, a free port)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from testbed.servers import clean_env, free_port, port_in_use, wait_until_healthy
from tests.support import REPO_ROOT


def serve_command(db: Path, port: int, *extra: str) -> list[str]:
    """``python -m orthosis serve`` on ``port`` with ``db``, no 3D view.

    The e-stop listener takes a port the system chooses unless ``extra`` names one.
    """
    estop = [] if "--estop-port" in extra else ["--estop-port", "0"]
    return [
        sys.executable,
        "-m",
        "orthosis",
        "serve",
        "--port",
        str(port),
        "--db",
        str(db),
        "--no-viewer",
        *estop,
        *extra,
    ]


def start_server(
    db: Path, *extra: str, port: int | None = None, new_session: bool = False
) -> tuple[subprocess.Popen[str], str]:
    """Start a server process and wait until it answers; the process and its URL.

    When the free port chosen was taken by another process before the server bound it,
    the server is started again on another (up to three times, only without ``port``).
    """
    for attempt in range(3):
        chosen = port or free_port()
        proc = subprocess.Popen(
            serve_command(db, chosen, *extra),
            cwd=REPO_ROOT,
            env=clean_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=new_session,
        )
        url = f"http://127.0.0.1:{chosen}"
        try:
            wait_healthy(proc, url)
        except AssertionError as exc:
            if port is None and attempt < 2 and port_in_use(str(exc)):
                continue
            raise
        return proc, url
    raise AssertionError("unreachable")


def wait_healthy(proc: subprocess.Popen[str], url: str, timeout_s: float = 90.0) -> None:
    """Wait until ``url``'s health answers (fails, with the server's output, when it does not).

    90 s: beside CPU-bound programs a server's start (imports, the e-stop listener's
    process, the database) was measured past 30 s; a healthy one answers as soon as it can.
    """
    try:
        wait_until_healthy(proc, url, timeout_s)
    except RuntimeError as exc:
        proc.kill()  # still starting, or exited: its output says which step it was in
        output = proc.communicate(timeout=30)[0]
        raise AssertionError(f"{exc}: {output}") from None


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
