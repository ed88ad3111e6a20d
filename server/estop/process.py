"""The e-stop listener in a process of its own: it never waits for the server's interpreter lock.

A thread of the server process answering the e-stop (:class:`EstopListener`) still
takes turns with every other thread for the interpreter lock: with 50 history fetches
running it waited up to 47 ms for it (``benchmarks/estop_load.py``). So the listener
runs in a child process (``orthosis-estop``, spawned at start-up, ``nice`` -10 when
allowed) that shares one thing with the server: the :class:`EstopLine`, a press counter
in shared memory. A press raises the e-stop of the running session's loop, which reads
the line at every tick (:class:`~control_core.runtime.commands.LineEstop`), without the
server process taking part.

The child applies the app's Host, Origin and token rules; its back-off on wrong
tokens is its own (it cannot share the app's buckets). Its answer carries the id of the
last session started and the state ``"requested"`` (it does not know whether that
session still runs; ``GET /api/status`` does). It ends when the server stops it, or
when the server process dies (its end of the pipe closes).

**Supervision.** The listener's loop stamps a heartbeat in shared memory at every turn
(at least every 0.1 s). :meth:`EstopProcess.check` (called by the server's
:class:`~server.supervision.EstopWatch` ten times a second) restarts the process on
the same port when it has died or its heartbeat is older than :data:`HUNG_AFTER_S`, and
counts it: ``GET /api/health`` says how the listener is and how often it was restarted,
and the page shows it.

Concurrency: :meth:`EstopProcess.start` and :meth:`EstopProcess.stop` from one thread.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
import time
from dataclasses import asdict, dataclass
from multiprocessing.process import BaseProcess
from multiprocessing.sharedctypes import Synchronized

from control_core.realtime import request_realtime_priority
from control_core.runtime.commands import EstopLine
from server.estop.listener import EstopListener
from server.http.origin_policy import HostOriginPolicy
from server.http.ratelimit import FailedAuthLimiter

log = logging.getLogger("orthosis.server")

NICE = -10
"""Scheduling niceness of the listener's process when real-time priority is not granted."""

REALTIME_PRIORITY = 40
"""SCHED_FIFO priority asked for the listener's process (below the control loop's 50).

Its loop sleeps in ``select`` and answers in microseconds, so it takes the CPU only to
answer; beside CPU-bound programs at normal priority (and a test run's processes) it
otherwise went unscheduled for up to a second."""

HUNG_AFTER_S = 1.0
"""A listener whose heartbeat is older than this is taken for hung, killed and restarted."""


@dataclass
class ListenerHealth:
    """How the e-stop listener is, as ``GET /api/health`` tells it.

    Attributes:
        state: ``up`` (answering), ``restarting`` (found dead or hung, a new one being
            started) or ``down`` (it could not be restarted: only the app's own
            ``POST /api/estop`` stops then).
        restarts: Times it was found dead or hung and restarted.
        last_problem: What was found the last time (None: never).
        last_problem_at: When (wall time, seconds).
    """

    state: str = "up"
    restarts: int = 0
    last_problem: str | None = None
    last_problem_at: float | None = None

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


class _LineTarget:
    """What the listener stops from its own process: the shared line."""

    def __init__(self, line: EstopLine) -> None:
        self.line = line

    def estop(self, reason: str = "e-stop (operator, e-stop port)") -> int | None:
        self.line.press(reason)
        return self.line.session_id

    def state(self) -> str:
        return "requested"


def estop_process_main(
    line: EstopLine,
    host: str,
    port: int,
    policy: HostOriginPolicy,
    token: str | None,
    heartbeat: Synchronized[float],
    conn: multiprocessing.connection.Connection,
) -> None:
    """Entry point of the listener's process (see the module docstring)."""
    for signum in (signal.SIGINT, signal.SIGTERM):  # the server stops it, last
        signal.signal(signum, signal.SIG_IGN)
    if not request_realtime_priority(REALTIME_PRIORITY):
        with contextlib.suppress(OSError):
            os.nice(NICE)

    def beat() -> None:
        heartbeat.value = time.monotonic()

    listener = EstopListener(
        _LineTarget(line),
        host=host,
        port=port,
        policy=policy,
        token=token,
        limiter=FailedAuthLimiter(),
        heartbeat=beat,
    )
    try:
        bound = listener.start()
    except OSError as exc:
        conn.send(("error", f"cannot listen for the e-stop on {host}:{port}: {exc}"))
        return
    conn.send(("port", bound))
    with contextlib.suppress(EOFError, OSError):
        conn.recv()  # "stop", or EOF when the server process has gone
    listener.stop()


class EstopProcess:
    """The listener's process, seen from the server.

    Args:
        line: The shared e-stop button (also handed to every session's loop).
        host: Address to bind (the app's).
        port: Port to bind (0: any free port; :attr:`port` tells which).
        policy: The app's Host and Origin rules.
        token: The app's token (None: none required).
    """

    def __init__(self, line: EstopLine, *, host: str, port: int, policy: HostOriginPolicy, token: str | None) -> None:
        self.line = line
        self._host, self._policy, self._token = host, policy, token
        self._requested_port = port
        self.port: int | None = None
        self._process: BaseProcess | None = None
        self._conn: multiprocessing.connection.Connection | None = None
        self._ctx = multiprocessing.get_context("spawn")
        self._heartbeat: Synchronized[float] = self._ctx.Value("d", 0.0)
        self.health = ListenerHealth()
        self._lock = threading.Lock()  # a check and a stop never overlap
        self._stopped = False

    def start(self, timeout_s: float = 30.0) -> int:
        """Spawn the process and wait until it listens; returns its port.

        Raises:
            OSError: The port cannot be bound, or the process did not start in time.
        """
        ctx = self._ctx
        ours, theirs = ctx.Pipe()
        port = self.port if self.port is not None else self._requested_port  # a restart keeps the port
        args = (self.line, self._host, port, self._policy, self._token, self._heartbeat, theirs)
        self._heartbeat.value = time.monotonic()
        process = ctx.Process(target=estop_process_main, name="orthosis-estop", args=args, daemon=True)
        process.start()
        theirs.close()
        self._process, self._conn = process, ours
        if not ours.poll(timeout_s):
            self._stop()
            raise OSError("the e-stop listener's process did not start in time")
        kind, value = ours.recv()
        if kind != "port":
            self._stop()
            raise OSError(str(value))
        self.port = int(value)
        return self.port

    @property
    def alive(self) -> bool:
        """True while the process runs."""
        return self._process is not None and self._process.is_alive()

    def heartbeat_age_s(self) -> float:
        """Seconds since the listener's loop last turned."""
        return time.monotonic() - float(self._heartbeat.value)

    def problem(self) -> str | None:
        """What is wrong with the listener (dead, hung), or None."""
        if self._process is None:
            return None  # not started, or stopped on purpose
        if not self._process.is_alive():
            return f"the e-stop listener's process ended (exit code {self._process.exitcode})"
        age_s = self.heartbeat_age_s()
        if age_s > HUNG_AFTER_S:
            return f"the e-stop listener did not turn for {age_s:.1f} s (hung)"
        return None

    def check(self) -> bool:
        """Restart the listener when it is dead or hung; True when it is up (blocking: run in a thread)."""
        with self._lock:
            if self._stopped:
                return False
            return self._check()

    def _check(self) -> bool:
        problem = self.problem()
        if problem is None:
            if self._process is not None:
                self.health.state = "up"
            return True
        log.error("%s: restarting it on port %s", problem, self.port)
        self.health.state = "restarting"
        self.health.restarts += 1
        self.health.last_problem = problem
        self.health.last_problem_at = time.time()
        self._kill()
        try:
            self.start()
        except OSError as exc:
            log.error("the e-stop listener could not be restarted: %s", exc)
            self.health.state = "down"
            self.health.last_problem = f"{problem}; the restart failed: {exc}"
            return False
        self.health.state = "up"
        return True

    def _kill(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._process is not None:
            if self._process.is_alive():
                self._process.kill()
            self._process.join(2.0)
            self._process = None

    def stop(self) -> None:
        """Stop the process for good (safe to call twice)."""
        with self._lock:
            self._stopped = True
            self._stop()

    def _stop(self) -> None:
        if self._conn is not None:
            with contextlib.suppress(OSError):
                self._conn.send("stop")
            self._conn.close()
            self._conn = None
        if self._process is not None:
            self._process.join(3.0)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(1.0)
            self._process = None
