"""The control process: its entry point, and the pipe protocol with its parent.

:func:`control_process_main` runs in the child that
:class:`~control_core.runtime.process_runner.ProcessSessionRunner` spawns. It builds the
actuator from its backend name and options (a CAN bus or an emulated motor cannot cross
a process boundary), runs an ordinary
:class:`~control_core.runtime.runner.SessionRunner` whose samples go into the shared
ring and whose e-stop signal is the shared one, and forwards the parent's commands.

Messages to the parent (:class:`ChildMessage` kinds, over the events pipe):
``refused`` (reason), ``started`` (start angle), ``event`` (an :class:`Event`),
``timing`` (the timing figures, twice a second), ``loop_ended`` (last tick done, motor
at zero; the actuator is being stopped), ``done`` (outcome, reason).

If the parent dies, the child sees the command pipe close and e-stops.

**Nothing on the loop's path waits for another thread.** The loop thread's events (and
its end) go into a queue in memory (``queue.SimpleQueue``: no lock a preempted thread
could hold); the process' main thread, which also forwards commands and reports timing,
writes them to the pipe within ``COMMAND_POLL_S``. That thread runs at SCHED_FIFO
``HELPER_PRIORITY`` (below the loop's) when the loop asks for real-time priority, so a
busy machine cannot deschedule it while it holds the interpreter lock the loop needs.

SIGINT and SIGTERM are ignored here: sent to a whole process group (Ctrl+C in a
terminal, a service manager's stop), they are meant for the server, which then stops the
session in order. The parent starts this process with both blocked, so they cannot kill
it either before the interpreter has got this far.
"""

from __future__ import annotations

import contextlib
import enum
import multiprocessing.connection
import queue
import signal
import threading
import time
from typing import Any

from control_core.contract import Event
from control_core.realtime import request_realtime_priority
from control_core.runtime.commands import Command, EstopSignal
from control_core.runtime.config import RunConfig
from control_core.runtime.interface import StartRefusedError
from control_core.runtime.ring import SampleRing
from control_core.runtime.runner import SessionRunner

TIMING_EVERY_S = 0.5
"""Interval of the child's timing reports."""

COMMAND_POLL_S = 0.01
"""How often the main thread looks for commands and forwards the loop's events."""
HELPER_PRIORITY = 10
"""SCHED_FIFO priority of the control process' main thread (the loop's is 50)."""

PARENT_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""Signals the control process leaves to its parent (see the module docstring)."""


class ChildMessage(enum.StrEnum):
    """Kinds of message from the control process to its parent."""

    REFUSED = "refused"
    STARTED = "started"
    EVENT = "event"
    TIMING = "timing"
    LOOP_ENDED = "loop_ended"
    DONE = "done"


class _PipeEvents:
    """The child's side of the events pipe; ``put`` as the loop expects of a queue.

    ``put`` and ``post`` (the loop thread) only queue the message; :meth:`flush` (the
    main thread) writes what is queued, in order, before anything it sends itself.
    """

    def __init__(self, conn: multiprocessing.connection.Connection) -> None:
        self._conn = conn
        self._lock = threading.Lock()
        self._queued: queue.SimpleQueue[tuple[Any, ...]] = queue.SimpleQueue()

    def put(self, item: Event, /) -> None:
        self._queued.put((ChildMessage.EVENT, item))

    def post(self, kind: ChildMessage, *args: Any) -> None:
        """Queue a message from the loop thread (never blocks)."""
        self._queued.put((kind, *args))

    def flush(self) -> None:
        """Write the queued messages to the pipe (the main thread)."""
        with self._lock:
            while True:
                try:
                    message = self._queued.get_nowait()
                except queue.Empty:
                    return
                with contextlib.suppress(OSError):
                    self._conn.send(message)

    def send(self, kind: ChildMessage, *args: Any) -> None:
        """Write a message of the main thread's own, after what the loop queued."""
        self.flush()
        with self._lock, contextlib.suppress(OSError):
            self._conn.send((kind, *args))


def control_process_main(
    backend: str,
    backend_options: dict[str, Any],
    config: RunConfig,
    commands: multiprocessing.connection.Connection,
    events: multiprocessing.connection.Connection,
    ring: SampleRing,
    estop: EstopSignal,
) -> None:
    """Entry point of the control process (see the module docstring)."""
    from control_core.actuators.registry import create_actuator

    for signum in PARENT_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)

    out = _PipeEvents(events)
    try:
        actuator = create_actuator(backend, **backend_options)
    except Exception as exc:
        out.send(ChildMessage.REFUSED, f"actuator {backend!r} could not be created: {exc}")
        return
    runner = SessionRunner(
        actuator,
        config,
        sample_queue=ring.writer(),
        event_queue=out,
        estop=estop,
        on_loop_end=lambda: out.post(ChildMessage.LOOP_ENDED),
    )
    try:
        angle_rad = runner.start()
    except StartRefusedError as exc:
        out.send(ChildMessage.REFUSED, str(exc))
        return
    out.send(ChildMessage.STARTED, angle_rad)
    if config.realtime_priority:
        request_realtime_priority(HELPER_PRIORITY)
    _serve_commands(runner, commands, out)
    runner.join(10.0)
    out.send(ChildMessage.TIMING, runner.timing().as_dict())
    out.send(ChildMessage.DONE, str(runner.outcome), runner.reason)


def _serve_commands(runner: SessionRunner, commands: multiprocessing.connection.Connection, out: _PipeEvents) -> None:
    """Forward the parent's commands to the loop and report timing, until the loop ends."""
    next_timing = time.monotonic() + TIMING_EVERY_S
    while not runner.finished.is_set():
        try:
            if commands.poll(COMMAND_POLL_S):
                command: Command = commands.recv()
                runner.submit(command)
        except (EOFError, OSError):
            runner.estop("lost the connection to the server process")
            runner.join(5.0)
            return
        out.flush()
        now = time.monotonic()
        if now >= next_timing:
            out.send(ChildMessage.TIMING, runner.timing().as_dict())
            next_timing = now + TIMING_EVERY_S
