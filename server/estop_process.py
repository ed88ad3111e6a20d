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

Concurrency: :meth:`EstopProcess.start` and :meth:`EstopProcess.stop` from one thread.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.connection
import os
import signal
from multiprocessing.process import BaseProcess

from control_core.runtime.commands import EstopLine
from server.estop_listener import EstopListener
from server.origin_policy import HostOriginPolicy
from server.ratelimit import FailedAuthLimiter

NICE = -10
"""Scheduling niceness of the listener's process (when the OS allows it)."""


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
    conn: multiprocessing.connection.Connection,
) -> None:
    """Entry point of the listener's process (see the module docstring)."""
    for signum in (signal.SIGINT, signal.SIGTERM):  # the server stops it, last
        signal.signal(signum, signal.SIG_IGN)
    with contextlib.suppress(OSError):
        os.nice(NICE)
    listener = EstopListener(
        _LineTarget(line), host=host, port=port, policy=policy, token=token, limiter=FailedAuthLimiter()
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
        self._args = (line, host, port, policy, token)
        self.port: int | None = None
        self._process: BaseProcess | None = None
        self._conn: multiprocessing.connection.Connection | None = None

    def start(self, timeout_s: float = 30.0) -> int:
        """Spawn the process and wait until it listens; returns its port.

        Raises:
            OSError: The port cannot be bound, or the process did not start in time.
        """
        ctx = multiprocessing.get_context("spawn")
        ours, theirs = ctx.Pipe()
        process = ctx.Process(target=estop_process_main, name="orthosis-estop", args=(*self._args, theirs), daemon=True)
        process.start()
        theirs.close()
        self._process, self._conn = process, ours
        if not ours.poll(timeout_s):
            self.stop()
            raise OSError("the e-stop listener's process did not start in time")
        kind, value = ours.recv()
        if kind != "port":
            self.stop()
            raise OSError(str(value))
        self.port = int(value)
        return self.port

    @property
    def alive(self) -> bool:
        """True while the process runs."""
        return self._process is not None and self._process.is_alive()

    def stop(self) -> None:
        """Stop the process (safe to call twice)."""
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
