"""Running the app under uvicorn until a signal ends it (what ``orthosis serve`` does).

:func:`serve` opens the database once (a problem is reported before anything starts),
builds the app and runs uvicorn in this thread. On SIGTERM or Ctrl+C, the running
session's safe stop is requested at once (from the signal handler, without waiting),
then uvicorn shuts down and the lifespan waits for the session to close as ``stopped``.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import socket
import sqlite3
import sys
from collections.abc import Iterator
from types import FrameType
from typing import Any

import uvicorn

from server.http.connections import uvicorn_options
from server.settings import Settings

log = logging.getLogger("orthosis.server")

_NO_PSYCOPG = "the clinic database needs psycopg: pip install 'knee-orthosis[clinic]'"


class _Server(uvicorn.Server):
    """uvicorn's server, asking the running session to stop as soon as a signal arrives.

    uvicorn re-raises the signal after its graceful shutdown (the process then dies of
    SIGTERM); once the session is closed and the database too, a clean exit (status 0)
    is what a service manager and a terminal user expect, so the signal is not re-raised.
    """

    signals_received: tuple[int, ...] = ()

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        with super().capture_signals():
            yield
            self.signals_received = tuple(self._captured_signals)
            self._captured_signals.clear()

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        app = self.config.loaded_app if self.config.loaded else None
        service = _find_service(app)
        if service is not None:
            service.request_shutdown()
        super().handle_exit(sig, frame)


def _find_service(app: Any) -> Any:
    # uvicorn wraps the app in middleware; walk down to the FastAPI instance.
    for _ in range(10):
        if app is None:
            return None
        state = getattr(app, "state", None)
        if state is not None and hasattr(state, "service"):
            return state.service
        app = getattr(app, "app", None)
    return None


def check_database(settings: Settings) -> str | None:
    """Make sure the database can be served; the error text when it cannot.

    A server that records must be the database's only owner (a live owner is named, with
    the option that still lets this one show the history); a read-only one needs a
    database that exists. The file is created and migrated here when missing.
    """
    from sessions.errors import NotWritableError, StoreError
    from sessions.owner import DatabaseOwnedError, DatabaseOwner
    from sessions.read_only import ReadOnlyStore
    from sessions.storage.connection import check_writable
    from sessions.store import SessionStore

    if settings.store_url is not None:
        return _check_station(settings.store_url)
    if settings.clinic_url is not None and not _has_psycopg():
        return _NO_PSYCOPG
    try:
        if settings.read_only:
            ReadOnlyStore(settings.db_path).close()
            return None
        check_writable(settings.db_path)  # before the owner file is made beside it
        with DatabaseOwner(settings.db_path):
            SessionStore(settings.db_path).close()
    except DatabaseOwnedError as exc:
        return f"{exc}; stop it first, or add --read-only to show its history without recording"
    except NotWritableError as exc:
        hint = "; add --read-only to show its history without recording" if settings.db_path.exists() else ""
        return f"cannot record into the database: {exc}{hint}"
    except (StoreError, OSError, sqlite3.Error) as exc:
        return f"cannot open the database {settings.db_path}: {exc}"
    return None


def _has_psycopg() -> bool:
    try:
        import psycopg  # noqa: F401
    except ImportError:
        return False
    return True


def _check_station(url: str) -> str | None:
    from sessions.errors import StoreError

    try:
        from sessions.clinic.station import StationStore
    except ImportError:
        return _NO_PSYCOPG

    try:
        StationStore(url).close()
    except StoreError as exc:  # the message names no credentials
        return f"cannot serve the clinic database: {exc}"
    return None


class PortError(RuntimeError):
    """A port the server needs cannot be bound (in use, or not allowed); the message says which option changes it."""


def _bind(host: str, port: int, option: str) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        reason = "is in use (another server?)" if exc.errno == errno.EADDRINUSE else f"cannot be bound: {exc}"
        raise PortError(f"port {port} on {host} {reason}; choose another with {option}") from None
    sock.set_inheritable(True)
    return sock


def bind_ports(settings: Settings) -> socket.socket:
    """The HTTP port's socket, bound now (uvicorn serves on it); the e-stop listener's port probed.

    The HTTP socket is bound before the app starts, not by uvicorn after it: a port free
    when checked was taken by another program during the seconds of start-up (beside
    CPU-bound programs), and the server then failed with uvicorn's bind error, after
    having started.

    Raises:
        PortError: A port is in use or cannot be bound.
    """
    http = _bind(settings.host, settings.port, "--port (ORTHOSIS_PORT)")
    estop = settings.effective_estop_port()
    if estop != 0:  # bound by the listener's own process as the app starts: probed here
        try:
            _bind(settings.host, estop, "--estop-port (ORTHOSIS_ESTOP_PORT)").close()
        except PortError:
            http.close()
            raise
    return http


def serve(settings: Settings, *, log_level: str = "info", access_log: bool = False) -> int:
    """Run the server until SIGTERM / Ctrl+C; returns the exit code."""
    from server.app import create_app  # heavy imports only when serving

    try:
        sock = bind_ports(settings)
    except PortError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    with sock:
        problem = check_database(settings)
        if problem is not None:
            print(f"error: {problem}", file=sys.stderr)
            return 2

        logging.basicConfig(level=log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
        app = create_app(settings)
        config = uvicorn.Config(
            app,
            host=settings.host,
            port=settings.port,
            log_level=log_level,
            timeout_graceful_shutdown=3,
            lifespan="on",
            access_log=access_log,
            **uvicorn_options(header_timeout_s=settings.request_timeout_s),
        )
        server = _Server(config)
        print(f"orthosis: http://{settings.host}:{settings.port}/  (3D view at /viser/, API docs at /docs)", flush=True)
        server.run(sockets=[sock])
    return 0 if server.started else 1
