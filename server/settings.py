"""Server settings: command-line options over environment variables over defaults.

Every option has an environment variable (``ORTHOSIS_HOST``, ``ORTHOSIS_PORT``,
``ORTHOSIS_DB``, ``ORTHOSIS_TOKEN``, ``ORTHOSIS_BACKEND``, ``ORTHOSIS_VISER_PORT``,
``ORTHOSIS_CORS_ORIGIN``, ``ORTHOSIS_LOOP`` = ``process`` or ``thread``,
``ORTHOSIS_ALLOWED_HOSTS`` (comma-separated), ``ORTHOSIS_ESTOP_PORT``, ``ORTHOSIS_VIEW_PORT``,
``ORTHOSIS_MAX_BODY_BYTES``, ``ORTHOSIS_STORE`` (a path, or the clinic database's URL
for the station), ``ORTHOSIS_CLINIC``). The defaults
are the safe ones: loopback only, the simulated leg, the database in the user's data folder, no CORS.

Binding an address other than loopback without a token is refused
(:meth:`Settings.check` raises :class:`SettingsError` with the message a CLI shows).
"""

from __future__ import annotations

import ipaddress
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

from control_core.actuators.registry import backend_names
from server.http.request_limits import DEFAULT_BODY_TIMEOUT_S, DEFAULT_MAX_BODY_BYTES
from sessions.clinic.connection import is_postgres_url
from sessions.paths import default_db_path

ENV_PREFIX = "ORTHOSIS_"
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8000
DEFAULT_VISER_PORT = 8080
DEFAULT_BACKEND = "sim"


class SettingsError(ValueError):
    """The settings are inconsistent or unsafe; the message says what to change."""


def is_loopback(host: str) -> bool:
    """True when ``host`` only accepts connections from this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class Settings:
    """Everything the app needs to start.

    Attributes:
        host: Address uvicorn binds (loopback unless a token is set).
        port: HTTP port.
        db_path: SQLite database file (created when missing).
        token: Access token; None means no token (loopback only).
        backend: Default actuator backend of new sessions.
        viser_port: viser's own loopback port (0: any free port). viser moves to the
            next free port when this one is taken; the app detects and reports it.
        cors_origins: Origins allowed by CORS; empty means no CORS middleware at all.
        web_dir: Folder of the static page served at ``/`` (None: the repo's ``web/``).
        viewer: Start the viser 3D view (tests of the REST API may turn it off).
        shutdown_timeout_s: How long the shutdown waits for a running session to end.
        demo_subjects: Create the paper's subjects A and B at start when missing (demo).
        read_only: Show the database's history only (no sessions, no changes, no
            ownership): for a database another server owns, or a copy.
        can_trace_dir: Write each CAN session's trace there, one file per session,
            linked from the session's record.
        can_bus_options: More ``can.Bus`` keywords, as python-can's tools take them
            (``KEY=VALUE``; numbers and true/false are converted).
        store_url: The clinic database (libpq URL or connection string) this server
            serves as the review station: every device's history, no control loop, no
            SQLite file (``--store postgresql://...``). Never shown (it may hold a password).
        clinic_url: The clinic database this device uploads its finished sessions to and
            shares patients with (``--clinic``); None: the device stands alone.
        can_options: Options of the ``can`` backend, python-can style (``interface``,
            ``channel``, ``bitrate``) plus ``motor_id`` and ``model``; e.g.
            ``(("interface", "socketcan"), ("channel", "can0"))``.
        allowed_hosts: Host names accepted in the ``Host`` header besides localhost, IP
            addresses and the bound host (``--allowed-host``; see ``server.http.host_origin``).
        estop_port: Port of the e-stop listener (``server.estop.listener``); None: the
            HTTP port + 1 (+ 2 when that is viser's); 0: any free port.
        view_port: Port the page embeds the 3D view from (``server.viewer.view_port``;
            0: any free port, told by ``/api/health``).
        max_body_bytes: Largest request body (413 above; ``server.http.request_limits``).
        request_timeout_s: Longest time a client may take to send a request's headers,
            and then its body (``server.http.connections``, ``server.http.request_limits``).
        loop_in_process: Run each session's control loop in a child process of its own
            (default). False runs it in a thread of the server process, where it shares
            the interpreter lock with the web server and the viewer (for debugging).
        switch_interval_s: The interpreter's GIL switch interval while the server runs
            (``sys.setswitchinterval``). None: 0.1 ms when the loop runs in a thread of
            this process (measured under 500 requests/s, 0.1 ms cut the loop's p99
            lateness from ~450 us to ~130 us), CPython's default when it runs in its own
            process (nothing here then competes with it for a lock).
    """

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    db_path: Path = field(default_factory=default_db_path)
    token: str | None = None
    backend: str = DEFAULT_BACKEND
    viser_port: int = DEFAULT_VISER_PORT
    cors_origins: tuple[str, ...] = ()
    web_dir: Path | None = None
    viewer: bool = True
    shutdown_timeout_s: float = 15.0
    demo_subjects: bool = False
    read_only: bool = False
    can_trace_dir: Path | None = None
    can_bus_options: tuple[tuple[str, str | int | float | bool], ...] = ()
    loop_in_process: bool = True
    switch_interval_s: float | None = None
    can_options: tuple[tuple[str, str | int], ...] = ()
    allowed_hosts: tuple[str, ...] = ()
    estop_port: int | None = None
    view_port: int = 0
    max_body_bytes: int = DEFAULT_MAX_BODY_BYTES
    request_timeout_s: float = DEFAULT_BODY_TIMEOUT_S
    store_url: str | None = field(default=None, repr=False)
    clinic_url: str | None = field(default=None, repr=False)

    @property
    def station(self) -> bool:
        """True for the clinic's review station (``--store postgresql://...``): no control loop."""
        return self.store_url is not None

    def effective_estop_port(self) -> int:
        """The e-stop listener's port (0: any free port; by default the HTTP port + 1, or + 2 if viser has + 1)."""
        if self.estop_port is not None:
            return self.estop_port
        return self.port + (2 if self.viser_port == self.port + 1 else 1)

    def bus_options(self) -> dict[str, object]:
        """The ``can`` backend's options: the CAN motor options and, under ``bus_options``, the extra bus keywords."""
        options: dict[str, object] = dict(self.can_options)
        if self.can_bus_options:
            options["bus_options"] = dict(self.can_bus_options)
        return options

    def effective_switch_interval_s(self) -> float | None:
        """The switch interval to set while serving (None: leave CPython's)."""
        if self.switch_interval_s is not None:
            return self.switch_interval_s
        return None if self.loop_in_process else 0.0001

    def check(self) -> Settings:
        """Refuse unsafe or impossible settings.

        Returns:
            ``self``, so ``Settings(...).check()`` chains.

        Raises:
            SettingsError: With a message naming the option to change.
        """
        if self.token is not None and not self.token.strip():
            raise SettingsError("--token / ORTHOSIS_TOKEN is empty; give a real token or none")
        if not is_loopback(self.host) and not self.token:
            raise SettingsError(
                f"refusing to bind {self.host}: an address other than loopback needs a token "
                "(--token or ORTHOSIS_TOKEN); or bind 127.0.0.1"
            )
        if self.backend not in backend_names():
            raise SettingsError(f"--backend {self.backend!r} is unknown; known: {', '.join(backend_names())}")
        for name, port in (("--port", self.port), ("--viser-port", self.viser_port)):
            if not 0 <= port <= 65535:
                raise SettingsError(f"{name} {port} is not a TCP port")
        if self.viser_port and self.viser_port == self.port:
            raise SettingsError("--viser-port must differ from --port")
        self._check_limits()
        self._check_clinic()
        return self

    def _check_clinic(self) -> None:
        if self.store_url is not None and self.clinic_url is not None:
            raise SettingsError("--store postgresql://... makes this server the clinic station; drop --clinic")
        if self.clinic_url is not None and self.read_only:
            raise SettingsError("--clinic needs a server that owns its database; drop --read-only")
        for name, url in (("--store", self.store_url), ("--clinic", self.clinic_url)):
            if url is not None and not url.strip():
                raise SettingsError(f"{name} is empty; give a postgresql:// URL or libpq connection string")

    def _check_limits(self) -> None:
        estop = self.effective_estop_port()
        if not 0 <= estop <= 65535:
            raise SettingsError(f"--estop-port {estop} is not a TCP port (the default is --port + 1)")
        if estop and estop in (self.port, self.viser_port):
            raise SettingsError("--estop-port must differ from --port and --viser-port")
        if not 0 <= self.view_port <= 65535:
            raise SettingsError(f"--view-port {self.view_port} is not a TCP port")
        if self.view_port and self.view_port in (self.port, self.viser_port, estop):
            raise SettingsError("--view-port must differ from --port, --viser-port and --estop-port")
        if not 1024 <= self.max_body_bytes <= 64 * 1024 * 1024:
            raise SettingsError("--max-body-bytes must be within [1024, 67108864]")
        if not 0.1 <= self.request_timeout_s <= 600:
            raise SettingsError("the request timeout must be within [0.1, 600] s")

    def resolved_web_dir(self) -> Path:
        """The static page folder: the configured one, else the installed package's, else the source tree's.

        A wheel ships the page as ``server/web/`` (package data); a source checkout has it
        at the top level, ``web/``.
        """
        if self.web_dir is not None:
            return self.web_dir
        here = Path(__file__).resolve().parent
        packaged = here / "web"
        return packaged if (packaged / "index.html").is_file() else here.parent / "web"

    def with_updates(self, **changes: object) -> Settings:
        """A copy with some fields changed."""
        return replace(self, **changes)  # type: ignore[arg-type]


def settings_from_env(env: Mapping[str, str] | None = None) -> Settings:
    """Settings from ``ORTHOSIS_*`` environment variables over the defaults (unchecked).

    Raises:
        SettingsError: A numeric variable is not a number.
    """
    env = os.environ if env is None else env

    def get(name: str) -> str | None:
        value = env.get(ENV_PREFIX + name, "").strip()
        return value or None

    def get_int(name: str, default: int) -> int:
        value = get(name)
        if value is None:
            return default
        try:
            return int(value)
        except ValueError:
            raise SettingsError(f"{ENV_PREFIX}{name}={value!r} is not an integer") from None

    origins = get("CORS_ORIGIN")
    store = get("STORE")
    return Settings(
        store_url=store if store is not None and is_postgres_url(store) else None,
        clinic_url=get("CLINIC"),
        host=get("HOST") or DEFAULT_HOST,
        port=get_int("PORT", DEFAULT_PORT),
        db_path=Path(store) if store is not None and not is_postgres_url(store) else default_db_path(env),
        token=get("TOKEN"),
        backend=get("BACKEND") or DEFAULT_BACKEND,
        viser_port=get_int("VISER_PORT", DEFAULT_VISER_PORT),
        cors_origins=tuple(o.strip() for o in origins.split(",") if o.strip()) if origins else (),
        loop_in_process=_loop_in_process(get("LOOP")),
        read_only=(get("READ_ONLY") or "0").lower() in ("1", "true", "yes"),
        can_options=_can_options(get),
        allowed_hosts=tuple(h.strip() for h in (get("ALLOWED_HOSTS") or "").split(",") if h.strip()),
        estop_port=get_int("ESTOP_PORT", -1) if get("ESTOP_PORT") else None,
        view_port=get_int("VIEW_PORT", 0),
        max_body_bytes=get_int("MAX_BODY_BYTES", DEFAULT_MAX_BODY_BYTES),
    )


def _can_options(get: Callable[[str], str | None]) -> tuple[tuple[str, str | int], ...]:
    """``ORTHOSIS_CAN_INTERFACE``, ``_CHANNEL``, ``_BITRATE``, ``_MOTOR_ID``, ``_MODEL``."""
    out: list[tuple[str, str | int]] = []
    for name in ("interface", "channel", "bitrate", "motor_id", "model"):
        value = get("CAN_" + name.upper())
        if value is None:
            continue
        if name in ("bitrate", "motor_id"):
            try:
                out.append((name, int(value)))
            except ValueError:
                raise SettingsError(f"{ENV_PREFIX}CAN_{name.upper()}={value!r} is not an integer") from None
        else:
            out.append((name, value))
    return tuple(out)


def _loop_in_process(value: str | None) -> bool:
    if value is None or value == "process":
        return True
    if value == "thread":
        return False
    raise SettingsError(f"{ENV_PREFIX}LOOP={value!r}: use 'process' or 'thread'")
