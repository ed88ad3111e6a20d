"""Fixtures of the browser tests: the real app in a subprocess, Debian's chromium, a page
that records console errors.

The app is started as a user would (``orthosis serve``) on free loopback ports with a
fresh database, once for the whole module run; each test gets a new browser context.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest
from playwright.sync_api import Browser, ConsoleMessage, Page, Playwright, expect, sync_playwright

from testbed.servers import free_ports, port_in_use
from tests.support import REPO_ROOT
from tests.support.runtime import STALL_TOLERANT_SAFETY

REPO = REPO_ROOT
SCREENSHOTS = REPO / "test-output" / "screenshots"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]

# Console output that is not an error of the page. Each entry is justified:
IGNORED_CONSOLE = [
    # Software WebGL in the viser iframe: chromium warns (sometimes at "error" level)
    # that it falls back to SwiftShader / that a GL call is slow. Headless chromium has
    # no GPU; this says nothing about the page.
    re.compile(r"swiftshader|WebGL|GL_|GPU stall|GroupMarkerNotSet|Automatic fallback to software", re.I),
]


def _orthosis() -> str:
    exe = Path(sys.executable).with_name("orthosis")
    return str(exe) if exe.exists() else str(REPO / ".venv" / "bin" / "orthosis")


@dataclass
class App:
    """The running app: its base URL and a plain HTTP client on it."""

    base_url: str
    http: httpx.Client
    log_path: Path
    token: str | None = None
    pid: int | None = None
    """The server's process id (its process group's too)."""

    def server_pid(self) -> int:
        assert self.pid is not None
        return self.pid

    def create_subject(self, code: str, mass: float = 64.0, height: float = 1.76) -> dict:
        r = self.http.post("/api/subjects", json={"code": code, "body_mass_kg": mass, "height_m": height})
        assert r.status_code == 201, r.text
        return r.json()

    def session_total(self) -> int:
        r = self.http.get("/api/sessions", params={"limit": 1})
        assert r.status_code == 200, r.text
        return int(r.json()["total"])

    def wait_idle(self, timeout_s: float = 20.0) -> dict:
        """Wait until no session runs (state idle, faulted or estopped)."""
        deadline = time.monotonic() + timeout_s
        while True:
            status = self.http.get("/api/status").json()
            if status["state"] in ("idle", "faulted", "estopped"):
                return status
            assert time.monotonic() < deadline, f"a session still runs: {status}"
            time.sleep(0.05)

    def run_session(self, subject_id: int, duration_s: float = 2.0, **extra: object) -> dict:
        """Start a short sine session and wait for it to end."""
        self.wait_idle()
        body = {
            "subject_id": subject_id,
            "controller": {"kind": "apsmc", "preset": "default"},
            "trajectory": {"kind": "sine", "duration_s": duration_s},
            "safety": STALL_TOLERANT_SAFETY,
            "backend": "sim",
            **extra,
        }
        r = self.http.post("/api/sessions", json=body)
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        self.wait_idle(duration_s + 20)
        return self.http.get(f"/api/sessions/{sid}").json()

    def session(self, sid: int) -> dict:
        r = self.http.get(f"/api/sessions/{sid}")
        assert r.status_code == 200, r.text
        return r.json()


class ServerProcess:
    """``orthosis serve`` on fixed loopback ports and database, which a test may kill and start again.

    Args:
        tmp: Folder of the database and the server's log.
        extra: More ``orthosis serve`` options.
    """

    def __init__(self, tmp: Path, *extra: str) -> None:
        self.tmp = tmp
        self.extra = extra
        self.log_path = tmp / "server.log"
        self.proc: subprocess.Popen[bytes] | None = None
        self.started = False
        self._port_retries = 0
        self._choose_ports()

    def _choose_ports(self) -> None:
        """Free loopback ports for the server, its 3D view and its e-stop listener (kept across restarts)."""
        self.port, self.viser_port, self.estop_port = free_ports(3)
        if hasattr(self, "http"):
            self.http.close()
        self.http = httpx.Client(base_url=f"http://127.0.0.1:{self.port}", timeout=10.0)

    def start(self) -> App:
        """Start the server and wait until it answers ``/api/health``."""
        cmd = [
            _orthosis(),
            "serve",
            "--host",
            "127.0.0.1",
            "--port",
            str(self.port),
            "--db",
            str(self.tmp / "o.sqlite3"),
            "--viser-port",
            str(self.viser_port),
            "--estop-port",
            str(self.estop_port),
            *self.extra,
        ]
        with self.log_path.open("ab") as log:
            proc = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.proc = proc
        deadline = time.monotonic() + 60.0
        while True:
            if proc.poll() is not None:
                log_text = self.log_path.read_text()
                if not self.started and port_in_use(log_text) and self._port_retries < 3:
                    # Another process took a port between choosing it and binding it.
                    self._port_retries += 1
                    self._choose_ports()
                    return self.start()
                raise RuntimeError(f"orthosis serve exited with {proc.returncode}:\n{log_text}")
            with contextlib.suppress(httpx.HTTPError):
                if self.http.get("/api/health").status_code == 200:
                    break
            if time.monotonic() > deadline:
                raise RuntimeError(f"orthosis serve did not answer /api/health:\n{self.log_path.read_text()}")
            time.sleep(0.1)
        self.started = True
        token = self.extra[self.extra.index("--token") + 1] if "--token" in self.extra else None
        base_url = str(self.http.base_url).rstrip("/")
        return App(base_url=base_url, http=self.http, log_path=self.log_path, token=token, pid=proc.pid)

    def kill(self) -> None:
        """End the server at once (SIGKILL to its process group: no clean shutdown)."""
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        """End the server cleanly (SIGTERM), or kill it when it does not end in 10 s."""
        proc = self.proc
        if proc is not None and proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)

    def close(self) -> None:
        """Stop the server and close the client."""
        self.stop()
        self.http.close()


@contextlib.contextmanager
def run_app(tmp: Path, *extra: str) -> Iterator[App]:
    """``orthosis serve`` on free loopback ports with a fresh database in ``tmp``."""
    server = ServerProcess(tmp, *extra)
    try:
        yield server.start()
    finally:
        server.close()


@pytest.fixture(scope="session")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[App]:
    """The app shared by the tests (no token: loopback)."""
    with run_app(tmp_path_factory.mktemp("app")) as running:
        yield running


@pytest.fixture
def token_app(tmp_path: Path) -> Iterator[App]:
    """A second app that requires a token (and runs without the 3D view)."""
    with run_app(tmp_path, "--token", "bedside-" + os.urandom(6).hex(), "--no-viewer") as running:
        yield running


@pytest.fixture(autouse=True)
def no_session_left_running(request: pytest.FixtureRequest) -> Iterator[None]:
    """After a test on the shared app, stop a session it left running (a failed test must not fail the next)."""
    yield
    if "app" not in request.fixturenames:
        return
    shared: App = request.getfixturevalue("app")
    with contextlib.suppress(httpx.HTTPError):
        status = shared.http.get("/api/status").json()
        if status["state"] == "running" and status["session_id"]:
            shared.http.post(f"/api/sessions/{status['session_id']}/stop")
        shared.wait_idle(30.0)


@pytest.fixture(scope="session")
def playwright_instance() -> Iterator[Playwright]:
    with sync_playwright() as p:
        yield p


@pytest.fixture(scope="session")
def browser(playwright_instance: Playwright) -> Iterator[Browser]:
    b = playwright_instance.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
    yield b
    b.close()


@dataclass
class ConsoleLog:
    """Console errors and uncaught page errors seen during a test."""

    errors: list[str] = field(default_factory=list)
    allowed: list[re.Pattern[str]] = field(default_factory=list)

    def allow(self, pattern: str) -> None:
        """Accept console errors matching ``pattern`` (for errors the test provokes)."""
        self.allowed.append(re.compile(pattern))

    def on_console(self, msg: ConsoleMessage) -> None:
        if msg.type != "error":
            return
        loc = msg.location or {}
        text = f"{msg.text} ({loc.get('url', '')}:{loc.get('lineNumber', '')})"
        self.errors.append(text)

    def unexpected(self) -> list[str]:
        return [
            e
            for e in self.errors
            if not any(p.search(e) for p in IGNORED_CONSOLE) and not any(p.search(e) for p in self.allowed)
        ]


@pytest.fixture
def console() -> ConsoleLog:
    return ConsoleLog()


PAGE_TIMEOUT_MS = 10_000
"""How long a page's action, and an ``expect`` without a timeout of its own, waits. Beside two
CPU-bound programs, the pendulum page once took over 5 s (the ``expect`` default) to list
its patients after a navigation."""
expect.set_options(timeout=PAGE_TIMEOUT_MS)


@contextlib.contextmanager
def open_page(browser: Browser, base_url: str, console: ConsoleLog) -> Iterator[Page]:
    """A page in a fresh context; fails if the page logged an unexpected error."""
    context = browser.new_context(base_url=base_url, viewport={"width": 1400, "height": 1000}, accept_downloads=True)
    pg = context.new_page()
    pg.set_default_timeout(PAGE_TIMEOUT_MS)
    pg.on("console", console.on_console)
    pg.on("pageerror", lambda exc: console.errors.append(f"page error: {exc}"))
    try:
        yield pg
        errors = console.unexpected()
        assert not errors, "console errors:\n" + "\n".join(errors)
    finally:
        context.close()


@pytest.fixture
def page(browser: Browser, app: App, console: ConsoleLog) -> Iterator[Page]:
    """A fresh page on the shared app."""
    with open_page(browser, app.base_url, console) as pg:
        yield pg


@pytest.fixture
def token_page(browser: Browser, token_app: App, console: ConsoleLog) -> Iterator[Page]:
    """A fresh page on the app that requires a token."""
    with open_page(browser, token_app.base_url, console) as pg:
        yield pg


@pytest.fixture(scope="session")
def screenshots() -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    return SCREENSHOTS
