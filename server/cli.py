"""``orthosis serve`` (and the server behind ``orthosis demo``).

:func:`add_server_commands` adds ``serve`` to the ``orthosis`` parser (it is listed in
``orthosis.cli.COMMAND_PROVIDERS``); :func:`run_demo` is what ``orthosis demo`` runs:
the same server on the simulated leg, with a demo database and the paper's two
subjects ready.

Options fall back to ``ORTHOSIS_*`` environment variables, then to the safe defaults
(see :mod:`server.settings`). Unsafe settings (a public address without a token) print
``error: ...`` and exit with status 2 before anything starts.

On SIGTERM or Ctrl+C, the running session's safe stop is requested at once (from the
signal handler, without waiting), then uvicorn shuts down and the lifespan waits for
the session to close as ``stopped``.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sqlite3
import sys
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import uvicorn

from control_core.actuators.mit_codec import MOTOR_MODELS
from control_core.actuators.registry import backend_names
from server.settings import Settings, SettingsError, settings_from_env

if TYPE_CHECKING:
    SubParsers = argparse._SubParsersAction[argparse.ArgumentParser]

DEMO_DB = Path("out/demo/orthosis-demo.sqlite3")


def _add_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", help="address to bind (ORTHOSIS_HOST; default 127.0.0.1; others need a token)")
    p.add_argument("--port", type=int, help="HTTP port (ORTHOSIS_PORT; default 8000)")
    p.add_argument("--db", type=Path, metavar="PATH", help="SQLite database (ORTHOSIS_DB; default: user data folder)")
    p.add_argument("--token", help="access token (ORTHOSIS_TOKEN); required to bind a non-loopback address")
    p.add_argument("--backend", choices=backend_names(), help="default actuator backend (ORTHOSIS_BACKEND; sim)")
    p.add_argument("--viser-port", type=int, help="viser's internal loopback port (ORTHOSIS_VISER_PORT; 8080)")
    p.add_argument(
        "--cors-origin", action="append", default=None, metavar="ORIGIN", help="allow this CORS origin (repeatable)"
    )
    p.add_argument("--no-viewer", action="store_true", help="do not start the viser 3D view")
    can = p.add_argument_group("CAN motor (backend 'can'; python-can's names)")
    can.add_argument("--can-interface", help="python-can interface: socketcan, pcan, kvaser, slcan, gs_usb, ...")
    can.add_argument("--can-channel", help="python-can channel, e.g. can0 or PCAN_USBBUS1")
    can.add_argument("--can-bitrate", type=int, help="bit rate (default 1000000)")
    can.add_argument("--motor-id", type=int, help="the motor's CAN id (default 1)")
    can.add_argument("--motor-model", choices=sorted(MOTOR_MODELS), help="AK-series model (default AK80-9)")
    p.add_argument(
        "--loop-in-thread",
        action="store_true",
        help="run the control loop in a thread of the server process instead of its own process (ORTHOSIS_LOOP)",
    )
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    p.add_argument(
        "--access-log", action="store_true", help="log every HTTP request (off: it costs the loop time under load)"
    )


def add_server_commands(subparsers: SubParsers) -> argparse.ArgumentParser:
    """Add ``serve`` to ``orthosis``'s sub-commands; returns its parser."""
    p = subparsers.add_parser("serve", help="run the dashboard server (API, telemetry, 3D view, recorder)")
    _add_options(p)
    p.set_defaults(func=cmd_serve)
    return p


add_serve_command = add_server_commands
"""Alias (the name the server issue uses)."""


def settings_from_args(args: argparse.Namespace, base: Settings | None = None) -> Settings:
    """Command-line values over ``base`` (default: the environment over the defaults), checked.

    Raises:
        SettingsError: The combination is unsafe or invalid.
    """
    settings = base if base is not None else settings_from_env()
    changes: dict[str, Any] = {}
    for name, attr in (("host", "host"), ("port", "port"), ("db", "db_path"), ("token", "token")):
        value = getattr(args, name, None)
        if value is not None:
            changes[attr] = value
    for name in ("backend", "viser_port"):
        value = getattr(args, name, None)
        if value is not None:
            changes[name] = value
    if getattr(args, "cors_origin", None):
        changes["cors_origins"] = tuple(args.cors_origin)
    if getattr(args, "no_viewer", False):
        changes["viewer"] = False
    if getattr(args, "loop_in_thread", False):
        changes["loop_in_process"] = False
    can_options = dict(settings.can_options)
    for arg, key in (
        ("can_interface", "interface"),
        ("can_channel", "channel"),
        ("can_bitrate", "bitrate"),
        ("motor_id", "motor_id"),
        ("motor_model", "model"),
    ):
        value = getattr(args, arg, None)
        if value is not None:
            can_options[key] = value
    if can_options:
        changes["can_options"] = tuple(can_options.items())
    return settings.with_updates(**changes).check()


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


def _check_database(settings: Settings) -> str | None:
    """Open (create, migrate) the database once; the error text when that fails."""
    from sessions.errors import StoreError
    from sessions.store import SessionStore

    try:
        SessionStore(settings.db_path).close()
    except (StoreError, OSError, sqlite3.Error) as exc:
        return f"cannot open the database {settings.db_path}: {exc}"
    return None


def serve(settings: Settings, *, log_level: str = "info", access_log: bool = False) -> int:
    """Run the server until SIGTERM / Ctrl+C; returns the exit code."""
    from server.app import create_app  # heavy imports only when serving

    problem = _check_database(settings)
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
    )
    server = _Server(config)
    print(f"orthosis: http://{settings.host}:{settings.port}/  (3D view at /viser/, API docs at /docs)", flush=True)
    server.run()
    if server.signals_received:
        logging.getLogger("orthosis.server").info("stopped by signal %s", list(server.signals_received))
    return 0 if server.started else 1


def cmd_serve(args: argparse.Namespace) -> int:
    """``orthosis serve``."""
    try:
        settings = settings_from_args(args)
    except SettingsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return serve(settings, log_level=args.log_level, access_log=args.access_log)


def add_demo_options(p: argparse.ArgumentParser) -> None:
    """The options of ``orthosis demo`` (the serve options; the database defaults to a demo file)."""
    _add_options(p)


def run_demo(args: argparse.Namespace) -> int:
    """``orthosis demo``: the server on the simulated leg, demo database, subjects A and B ready.

    The database is ``<--out>/orthosis-demo.sqlite3`` (default ``out/demo``), never the
    clinical one; ``--db`` overrides it.
    """
    folder = getattr(args, "out", None)
    db = Path(folder) / DEMO_DB.name if folder else DEMO_DB
    base = settings_from_env().with_updates(backend="sim", db_path=db, demo_subjects=True)
    try:
        settings = settings_from_args(args, base)
    except SettingsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return serve(settings, log_level=getattr(args, "log_level", "info"), access_log=getattr(args, "access_log", False))
