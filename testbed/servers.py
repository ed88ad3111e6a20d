"""Run the real app under uvicorn in a background thread (tests, benchmarks).

>>> with ServerThread(Settings(db_path=tmp / "db.sqlite3", viser_port=0)) as srv:
...     httpx.get(srv.url + "/api/health")

The server binds 127.0.0.1 on a free port (its e-stop listener on another), and ends by itself when the ``with`` block
ends (the lifespan's shutdown runs: a session still running is stopped and closed).
"""

from __future__ import annotations

import os
import socket
import subprocess
import threading
import time
from types import TracebackType
from typing import Any, Self

import httpx
import uvicorn
from fastapi import FastAPI

from server.app import create_app
from server.http.connections import uvicorn_options
from server.settings import Settings


def clean_env(**extra: str) -> dict[str, str]:
    """This process's environment without ``ORTHOSIS_*`` settings, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("ORTHOSIS_")}
    env.update(extra)
    return env


def wait_until_healthy(proc: subprocess.Popen[Any], url: str, timeout_s: float = 30.0) -> None:
    """Wait until the server process ``proc`` answers ``url``'s ``/api/health``.

    Raises:
        RuntimeError: The process exited first, or did not answer within ``timeout_s``
            (it is killed then).
    """
    deadline = time.monotonic() + timeout_s
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"the server exited during start-up with {proc.returncode}")
        try:
            if httpx.get(url + "/api/health", timeout=1).status_code == 200:
                return
        except httpx.TransportError:
            pass
        if time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"the server did not answer {url}/api/health within {timeout_s} s")
        time.sleep(0.1)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now, and the one after it too.

    A server given only ``--port`` puts its e-stop listener on the next port, so both
    must be free (another test's server may hold the next one). Another process can
    still take either before the server binds: :func:`port_in_use` tells that refusal
    apart, so a test can start again on other ports.
    """
    return free_ports(1)[0]


def free_ports(count: int) -> tuple[int, ...]:
    """``count`` different TCP ports free on 127.0.0.1 right now, each with the one after it free too.

    Each port is held bound until all are chosen, so two of them are never the same (the
    kernel may hand out a port again as soon as it is released), and none is the one after
    another (where a server given only ``--port`` puts its e-stop listener).
    """
    held: list[socket.socket] = []
    ports: list[int] = []
    try:
        while len(ports) < count:
            s = socket.socket()
            held.append(s)
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
            taken = {p for chosen in ports for p in (chosen, chosen + 1)}
            if port < 65535 and port not in taken and port + 1 not in taken and _bindable(port + 1):
                ports.append(port)
    finally:
        for s in held:
            s.close()
    return tuple(ports)


def _bindable(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def port_in_use(output: str) -> bool:
    """Whether a server's output is its refusal to start on a port another process took."""
    return "is in use" in output


class ServerThread:
    """uvicorn serving ``create_app(settings)`` in a daemon thread.

    Args:
        settings: App settings; ``host`` is forced to 127.0.0.1 and ``port`` to a free
            port unless one is given.
        start_timeout_s: Longest wait for the server to accept connections.
    """

    def __init__(self, settings: Settings, *, start_timeout_s: float = 20.0) -> None:
        # Bound here and handed to uvicorn, which would bind only after the app's start-up:
        # a port chosen free could be taken meanwhile.
        self._socket = socket.socket()
        self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._socket.bind(("127.0.0.1", settings.port if settings.port not in (0, 8000) else 0))
        port = int(self._socket.getsockname()[1])
        estop_port = 0 if settings.estop_port is None else settings.estop_port
        self.settings = settings.with_updates(host="127.0.0.1", port=port, estop_port=estop_port)
        try:
            self.app: FastAPI = create_app(self.settings)
        except BaseException:
            self._socket.close()
            raise
        config = uvicorn.Config(
            self.app,
            host="127.0.0.1",
            port=port,
            log_level="warning",
            lifespan="on",
            timeout_graceful_shutdown=2,
            **uvicorn_options(header_timeout_s=self.settings.request_timeout_s),
        )
        self.server = uvicorn.Server(config)
        self._thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [self._socket]}, name="uvicorn", daemon=True
        )
        self._start_timeout_s = start_timeout_s

    @property
    def url(self) -> str:
        """``http://127.0.0.1:<port>``."""
        return f"http://127.0.0.1:{self.settings.port}"

    @property
    def estop_url(self) -> str:
        """``http://127.0.0.1:<e-stop port>/api/estop`` (the e-stop listener)."""
        return f"http://127.0.0.1:{self.app.state.estop_listener.port}/api/estop"

    @property
    def ws_url(self) -> str:
        """``ws://127.0.0.1:<port>``."""
        return f"ws://127.0.0.1:{self.settings.port}"

    def state(self, name: str) -> Any:
        """An object the lifespan put on ``app.state`` (``service``, ``store``, ``viewer``...)."""
        return getattr(self.app.state, name)

    def start(self) -> Self:
        """Start and wait until the server accepts connections."""
        self._thread.start()
        deadline = time.monotonic() + self._start_timeout_s
        while not self.server.started:
            if not self._thread.is_alive():
                raise RuntimeError("the server thread ended during start-up")
            if time.monotonic() > deadline:
                raise TimeoutError("the server did not start in time")
            time.sleep(0.01)
        return self

    def stop(self, timeout_s: float = 15.0) -> None:
        """Ask uvicorn to exit and wait for the lifespan shutdown to finish."""
        self.server.should_exit = True
        self._thread.join(timeout_s)
        self._socket.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()
