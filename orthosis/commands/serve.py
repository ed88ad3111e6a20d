"""``orthosis serve``: the dashboard server (API, telemetry, 3D view, recorder).

Options fall back to ``ORTHOSIS_*`` environment variables, then to the safe defaults
(see :mod:`server.settings`). Unsafe settings (a public address without a token) print
``error: ...`` and exit with status 2 before anything starts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from control_core.actuators.can.codec import MOTOR_MODELS
from control_core.actuators.registry import backend_names
from server.settings import Settings, SettingsError, settings_from_env
from sessions.clinic.connection import is_postgres_url

if TYPE_CHECKING:
    SubParsers = argparse._SubParsersAction[argparse.ArgumentParser]


def add_server_options(p: argparse.ArgumentParser) -> None:
    """The options shared by ``serve`` and ``demo``."""
    p.add_argument("--host", help="address to bind (ORTHOSIS_HOST; default 127.0.0.1; others need a token)")
    p.add_argument("--port", type=int, help="HTTP port (ORTHOSIS_PORT; default 8000)")
    p.add_argument("--db", type=Path, metavar="PATH", help="SQLite database (ORTHOSIS_DB; default: user data folder)")
    p.add_argument(
        "--store",
        metavar="PATH_OR_URL",
        help="the store: a SQLite file (as --db), or postgresql://... to serve the clinic database as the"
        " review station, without a control loop (ORTHOSIS_STORE)",
    )
    p.add_argument(
        "--clinic",
        metavar="URL",
        help="upload finished sessions to this clinic database and share its patients: a postgresql:// URL or"
        " libpq string; PG* variables and ~/.pgpass fill in the rest (ORTHOSIS_CLINIC)",
    )
    p.add_argument("--token", help="access token (ORTHOSIS_TOKEN); required to bind a non-loopback address")
    p.add_argument("--backend", choices=backend_names(), help="default actuator backend (ORTHOSIS_BACKEND; sim)")
    p.add_argument("--viser-port", type=int, help="viser's internal loopback port (ORTHOSIS_VISER_PORT; 8080)")
    p.add_argument(
        "--cors-origin", action="append", default=None, metavar="ORIGIN", help="allow this CORS origin (repeatable)"
    )
    p.add_argument(
        "--allowed-host",
        action="append",
        default=None,
        metavar="NAME",
        help="also accept this name in the Host header (repeatable; ORTHOSIS_ALLOWED_HOSTS)",
    )
    p.add_argument(
        "--estop-port", type=int, help="port of the e-stop listener (ORTHOSIS_ESTOP_PORT; default --port + 1)"
    )
    p.add_argument(
        "--view-port", type=int, help="port the page embeds the 3D view from (ORTHOSIS_VIEW_PORT; default: any free)"
    )
    p.add_argument("--max-body-bytes", type=int, help="largest request body (ORTHOSIS_MAX_BODY_BYTES; 65536)")
    p.add_argument("--no-viewer", action="store_true", help="do not start the viser 3D view")
    p.add_argument(
        "--read-only",
        action="store_true",
        help="show the database's history only, e.g. while another server owns it (ORTHOSIS_READ_ONLY)",
    )
    can = p.add_argument_group("CAN motor (backend 'can'; python-can's names)")
    can.add_argument("--can-interface", help="python-can interface: socketcan, pcan, kvaser, slcan, gs_usb, ...")
    can.add_argument("--can-channel", help="python-can channel, e.g. can0 or PCAN_USBBUS1")
    can.add_argument("--can-bitrate", type=int, help="bit rate (default: python-can's configuration)")
    can.add_argument("--motor-id", type=int, help="the motor's CAN id (stored in the device profile)")
    can.add_argument(
        "--motor-model", choices=sorted(MOTOR_MODELS), help="AK-series model (stored in the device profile)"
    )
    can.add_argument(
        "--can-option",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="another can.Bus option, as python-can's tools take it (repeatable)",
    )
    can.add_argument("--can-trace", type=Path, metavar="DIR", help="write each CAN session's trace to DIR")
    p.add_argument(
        "--loop-in-thread",
        action="store_true",
        help="run the control loop in a thread of the server process instead of its own process (ORTHOSIS_LOOP)",
    )
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    p.add_argument(
        "--access-log", action="store_true", help="log every HTTP request (off: it costs the loop time under load)"
    )


def add_parser(subparsers: SubParsers) -> argparse.ArgumentParser:
    """Add ``serve`` to ``orthosis``'s sub-commands; returns its parser."""
    p = subparsers.add_parser("serve", help="run the dashboard server (API, telemetry, 3D view, recorder)")
    add_server_options(p)
    p.set_defaults(func=cmd_serve)
    return p


_CAN_OPTIONS = (
    ("can_interface", "interface"),
    ("can_channel", "channel"),
    ("can_bitrate", "bitrate"),
    ("motor_id", "motor_id"),
    ("motor_model", "model"),
)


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
    for name in ("backend", "viser_port", "estop_port", "view_port", "max_body_bytes"):
        value = getattr(args, name, None)
        if value is not None:
            changes[name] = value
    store = getattr(args, "store", None)
    if store is not None:
        if is_postgres_url(store):
            changes["store_url"] = store
        else:
            changes["db_path"] = Path(store)
    if getattr(args, "clinic", None) is not None:
        changes["clinic_url"] = args.clinic
    if getattr(args, "cors_origin", None):
        changes["cors_origins"] = tuple(args.cors_origin)
    if getattr(args, "allowed_host", None):
        changes["allowed_hosts"] = tuple(args.allowed_host)
    if getattr(args, "no_viewer", False):
        changes["viewer"] = False
    if getattr(args, "loop_in_thread", False):
        changes["loop_in_process"] = False
    if getattr(args, "read_only", False):
        changes["read_only"] = True
    can_options = dict(settings.can_options)
    for arg, key in _CAN_OPTIONS:
        value = getattr(args, arg, None)
        if value is not None:
            can_options[key] = value
    if can_options:
        changes["can_options"] = tuple(can_options.items())
    if getattr(args, "can_option", None):
        changes["can_bus_options"] = tuple(parse_bus_option(text) for text in args.can_option)
    if getattr(args, "can_trace", None):
        changes["can_trace_dir"] = args.can_trace
    return settings.with_updates(**changes).check()


def parse_bus_option(text: str) -> tuple[str, str | int | float | bool]:
    """``KEY=VALUE`` as python-can's tools read it: numbers and true/false converted.

    Raises:
        SettingsError: Not ``KEY=VALUE``.
    """
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise SettingsError(f"--can-option {text!r}: expected KEY=VALUE")
    value = value.strip()
    if value.lower() in ("true", "false"):
        return key.strip(), value.lower() == "true"
    for kind in (int, float):
        try:
            return key.strip(), kind(value)
        except ValueError:
            continue
    return key.strip(), value


def run_server(args: argparse.Namespace, base: Settings | None = None) -> int:
    """Check the settings and serve until a signal; the exit code."""
    from server.run import serve

    try:
        settings = settings_from_args(args, base)
    except SettingsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return serve(settings, log_level=getattr(args, "log_level", "info"), access_log=getattr(args, "access_log", False))


def cmd_serve(args: argparse.Namespace) -> int:
    """``orthosis serve``."""
    return run_server(args)
