"""The control loop in a child process of its own, behind the same interface.

In a server process the loop thread would share the interpreter lock with the web
server, the viewer and the recorder: a preempted thread holding it stalls the loop
(measured with a browser attached: hundreds of missed ticks, streaks of tens of ms).
In a child process the loop has the interpreter, and its SCHED_FIFO priority, alone.

:class:`ProcessSessionRunner` is a :class:`~control_core.runtime.interface.Runner`. The
child (:mod:`~control_core.runtime.control_process`) runs an ordinary
:class:`~control_core.runtime.runner.SessionRunner`; between the two:

- samples cross in the shared-memory ring (:mod:`~control_core.runtime.ring`), read here
  by a reader thread that feeds the bounded samples queue;
- events and timing figures come over a pipe (rare, small), commands go over another;
- the e-stop is a shared-memory signal the loop reads every tick (``SharedEstop`` of
  :mod:`~control_core.runtime.commands`): it never waits for a thread of either process.

If the child dies or hangs, the reader thread ends the session as faulted and releases the
motor when it outlives the child (:mod:`~control_core.runtime.watchdog`).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import multiprocessing.connection
import queue
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

from control_core.contract import FIELD_INDEX, Event, EventKind, Outcome, Sample, SampleFlag
from control_core.runtime.commands import Command, EstopSignal, SharedEstop
from control_core.runtime.config import RunConfig
from control_core.runtime.control_process import PARENT_SIGNALS, ChildMessage, control_process_main
from control_core.runtime.interface import CommandMethods, LoopState, StartRefusedError
from control_core.runtime.ring import RingReader, SampleRing
from control_core.runtime.sinks import SAMPLE_QUEUE_SIZE
from control_core.runtime.snapshot import ENDING_EVENTS, snapshot_dict
from control_core.runtime.timing import TimingStats
from control_core.runtime.watchdog import (
    HANG_TIMEOUT_S,
    TEARDOWN_TIMEOUT_S,
    HangWatch,
    death_reason,
    release_motor,
)
from control_core.safety import SafetyLimits
from control_core.validation import require_positive

_log = logging.getLogger(__name__)

START_TIMEOUT_S = 30.0
"""Longest the control process may take to build and start its actuator."""

_FLAGS = FIELD_INDEX["flags"]


class ProcessSessionRunner(CommandMethods):
    """A session's control loop running in a child process.

    Args:
        backend: Registry name of the actuator backend (built in the child).
        backend_options: Keyword options of the backend's factory (picklable).
        config: What to run.
        sample_queue: Where per-tick samples go (bounded; created when None).
        event_queue: Where events go (created when None).
        on_finish: Called (from the reader thread) with the outcome and reason.
        hang_timeout_s: A running control process that writes no tick for this long is
            taken as hung: it is killed and its motor released, as if it had died. Once
            its loop has ended, stopping the actuator may take up to ``teardown_timeout_s``
            after the last tick instead.
        teardown_timeout_s: See ``hang_timeout_s``.
        estop: The e-stop signal handed to the child (picklable at spawn: a
            :class:`SharedEstop` or a :class:`LineEstop`); a new SharedEstop when None.

    Concurrency: every public method may be called from any thread.
    """

    def __init__(
        self,
        backend: str,
        backend_options: dict[str, Any],
        config: RunConfig,
        *,
        sample_queue: queue.Queue[Sample] | None = None,
        event_queue: queue.Queue[Event] | None = None,
        on_finish: Callable[[Outcome, str], None] | None = None,
        hang_timeout_s: float = HANG_TIMEOUT_S,
        teardown_timeout_s: float = TEARDOWN_TIMEOUT_S,
        estop: EstopSignal | None = None,
    ) -> None:
        require_positive("hang_timeout_s", hang_timeout_s)
        require_positive("teardown_timeout_s", teardown_timeout_s)
        self.backend = backend
        self.backend_options = dict(backend_options)
        self.config = config
        self.samples: queue.Queue[Sample] = (
            sample_queue if sample_queue is not None else queue.Queue(maxsize=SAMPLE_QUEUE_SIZE)
        )
        self.events: queue.Queue[Event] = event_queue if event_queue is not None else queue.Queue()
        self._on_finish = on_finish
        self._watch = HangWatch(hang_timeout_s, teardown_timeout_s)
        self._ctx = multiprocessing.get_context("spawn")
        self._ring = SampleRing(self._ctx)
        self._rows = RingReader(self._ring)
        self._estop: EstopSignal = estop if estop is not None else SharedEstop(self._ctx)
        self._cmd_send: multiprocessing.connection.Connection | None = None
        self._evt_recv: multiprocessing.connection.Connection | None = None
        self._process: multiprocessing.process.BaseProcess | None = None
        self._reader: threading.Thread | None = None
        self._send_lock = threading.Lock()
        self._state = LoopState.IDLE
        self.exercise_end_t_s: float | None = None
        self._safety = config.safety
        self._timing: dict[str, Any] = {}
        self._loop_ended = False
        self.outcome: Outcome | None = None
        self.reason = ""
        self.start_angle_rad = float("nan")
        self.motor_released: bool | None = None
        """After the child died: whether the motor confirmed its release (None: not needed)."""
        self.finished = threading.Event()

    @property
    def dropped_samples(self) -> int:
        """Samples lost on the way to the queue (the ring overrun, or the queue full)."""
        return self._rows.dropped

    @property
    def hang_timeout_s(self) -> float:
        """Silence taken as a hang while the loop runs."""
        return self._watch.hang_timeout_s

    # ----- lifecycle ----------------------------------------------------------------

    def start(self) -> float:
        """Start the control process; returns the measured start angle.

        Raises:
            StartRefusedError: The child could not build or start the actuator, or the
                start was refused (angle outside the range of motion, ...).
        """
        if self._state != LoopState.IDLE:
            raise StartRefusedError("this runner has already been started")
        cmd_recv, cmd_send = self._ctx.Pipe(duplex=False)
        evt_recv, evt_send = self._ctx.Pipe(duplex=False)
        proc = self._ctx.Process(
            target=control_process_main,
            name="orthosis-control",
            args=(self.backend, self.backend_options, self.config, cmd_recv, evt_send, self._ring, self._estop),
            daemon=True,
        )
        # The child inherits the blocked signals (see control_process): a Ctrl+C or a
        # service manager's stop reaching the whole group cannot kill it while it starts.
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, PARENT_SIGNALS)
        try:
            proc.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        cmd_recv.close()
        evt_send.close()
        self._process, self._cmd_send, self._evt_recv = proc, cmd_send, evt_recv
        self.start_angle_rad = self._await_start(proc, evt_recv)
        self._state = LoopState.RUNNING
        self._reader = threading.Thread(target=self._read_loop, name="control-process-reader", daemon=True)
        self._reader.start()
        return self.start_angle_rad

    def _await_start(
        self, proc: multiprocessing.process.BaseProcess, conn: multiprocessing.connection.Connection
    ) -> float:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not conn.poll(min(remaining, 0.1)):
                if not proc.is_alive() or remaining <= 0:
                    released = self._abandon(kill=True)
                    raise StartRefusedError(f"the control process did not start{released}")
                continue
            try:
                message = conn.recv()
            except (EOFError, OSError):
                released = self._abandon(kill=True)
                raise StartRefusedError(f"the control process ended while starting{released}") from None
            if message[0] == ChildMessage.STARTED:
                return float(message[1])
            if message[0] == ChildMessage.REFUSED:
                self._abandon(kill=False)
                raise StartRefusedError(str(message[1]))
            self._handle(message)

    def _abandon(self, *, kill: bool) -> str:
        """End a start that failed; what the motor release did, for the message.

        ``kill``: the child failed without refusing in order (it died, or did not start
        in time); it is killed at once and its motor released, as it may have entered
        motor mode. A child that refused has stopped its actuator and exits by itself.
        """
        proc = self._process
        released = ""
        if proc is not None:
            if kill and proc.is_alive():
                proc.kill()
            proc.join(1.0 if kill else 5.0)
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)
                kill = True
            if kill:
                released = self._release_motor()
        for conn in (self._cmd_send, self._evt_recv):
            if conn is not None:
                conn.close()
        self._state = LoopState.FINISHED
        return released

    # ----- commands -----------------------------------------------------------------

    def submit(self, command: Command) -> None:
        """Send a command to the loop (taken at its next tick)."""
        if isinstance(command.limits, SafetyLimits):
            self._safety = command.limits
        conn = self._cmd_send
        if conn is None or self.finished.is_set():
            return
        with self._send_lock, contextlib.suppress(OSError):
            conn.send(command)

    def estop(self, reason: str = "e-stop") -> None:
        """Emergency stop: the loop sees the shared signal at its next tick."""
        self._estop.raise_estop(reason)

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the session to end; True when it has."""
        return self.finished.wait(timeout_s)

    # ----- state --------------------------------------------------------------------

    @property
    def state(self) -> str:
        """``idle``, ``running``, ``stopping`` or ``finished``."""
        return self._state

    @property
    def running(self) -> bool:
        """True until the session has ended."""
        return self._state in (LoopState.RUNNING, LoopState.STOPPING)

    @property
    def safety_limits(self) -> SafetyLimits:
        """The limits last sent to the supervisor."""
        return self._safety

    def timing(self) -> TimingStats:
        """The loop's timing statistics as last reported by the child (twice a second).

        ``ticks`` is always current: it is the ring's write counter.
        """
        t = self._timing
        ticks = self._ring.written
        if not t:
            return TimingStats(ticks, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, self.config.period_s, False)
        return TimingStats(**{**t, "ticks": max(int(t["ticks"]), ticks)})

    def snapshot(self) -> dict[str, Any]:
        """The latest tick's state and the loop state (same keys as SessionRunner's)."""
        status = str(self.outcome) if self.outcome is not None else "running"
        latest = self._ring.latest() or self._rows.last
        return snapshot_dict(self._state, status, self.reason, latest, self.dropped_samples, self.exercise_end_t_s)

    @property
    def child_pid(self) -> int | None:
        """Process id of the control process (None before start)."""
        return self._process.pid if self._process is not None else None

    # ----- the reader thread ----------------------------------------------------------

    def _drain_ring(self) -> None:
        sample = self._rows.drain(self.samples, self.events)
        resting = SampleFlag.SAFE_STOP | SampleFlag.WIND_DOWN  # the leg is being brought to rest
        if sample is not None and int(sample[_FLAGS]) & resting and self._state == LoopState.RUNNING:
            self._state = LoopState.STOPPING

    def _handle(self, message: tuple[Any, ...]) -> None:
        kind = message[0]
        if kind == ChildMessage.EVENT:
            self.events.put(self._take_event(message[1]))
        elif kind == ChildMessage.TIMING:
            self._timing = dict(message[1])
        elif kind == ChildMessage.LOOP_ENDED:
            self._loop_ended = True

    def _take_event(self, event: Event) -> Event:
        """Follow the loop's outcome from its events; END gets the parent's counters."""
        if event.kind in ENDING_EVENTS and self.exercise_end_t_s is None:
            self.exercise_end_t_s = event.t_s
        if event.kind == EventKind.END:
            # Every sample the child wrote precedes its END: hand them over first.
            self._drain_ring()
            self.outcome, self.reason = Outcome(event.data.get("status", Outcome.FAULTED)), event.reason
            data = dict(event.data)
            data["dropped_samples"] = data.get("dropped_samples", 0) + self.dropped_samples
            self._timing = dict(data.get("timing", self._timing))
            return Event(event.kind, event.tick, event.t_s, event.reason, data, event.wall_time_s)
        if event.kind == EventKind.SAFETY_TRIP:
            if self.outcome not in (Outcome.FAULTED, Outcome.ESTOPPED):  # the first fault's reason stays
                self.outcome, self.reason = Outcome.FAULTED, event.reason
        elif event.kind == EventKind.ESTOP:
            self.outcome, self.reason = Outcome.ESTOPPED, event.reason
        elif event.kind == EventKind.STOP:
            self.outcome, self.reason = Outcome.STOPPED, event.reason
        return event

    def _receive(self, conn: multiprocessing.connection.Connection) -> bool:
        """Handle what the child sent; True once its END (or ``done``) came."""
        ready = conn.poll(0.01)
        while ready:
            message = conn.recv()
            if message[0] == ChildMessage.DONE:
                return True
            self._handle(message)
            if message[0] == ChildMessage.EVENT and message[1].kind == EventKind.END:
                return True
            ready = conn.poll(0)
        return False

    def _read_loop(self) -> None:
        conn = self._evt_recv
        assert conn is not None
        watch = self._watch
        watch.progressed(self._rows.read_n, time.monotonic())
        try:
            while True:
                try:
                    ended = self._receive(conn)
                except (EOFError, OSError):
                    self._child_died()
                    return
                self._drain_ring()
                if ended:
                    return
                now_s = time.monotonic()
                watch.progressed(self._rows.read_n, now_s)
                silent_s = watch.hung(now_s, self._ring.written, self._loop_ended)
                if silent_s is not None:
                    self._kill_hung(silent_s)  # the pipe then reads EOF: _child_died
                elif watch.kill_overdue(now_s):
                    # Killed, yet the pipe is still open (a child stuck in the kernel, which
                    # SIGKILL waits on): end the session and release the motor regardless.
                    self._child_died()
                    return
        finally:
            if self._process is not None:
                self._process.join(5.0)
            self._finish()

    def _kill_hung(self, silent_s: float) -> None:
        _log.error("control process wrote no tick for %.2f s: killing it", silent_s)
        if self._process is not None:
            with contextlib.suppress(OSError, ValueError):
                self._process.kill()

    def _release_motor(self) -> str:
        """Release the motor after the child died; what happened, for the reason."""
        released, text = release_motor(self.backend, self.backend_options)
        if released is not None:
            self.motor_released = released
        return text

    def _child_died(self) -> None:
        self._drain_ring()
        self._state = LoopState.STOPPING
        if self._process is not None:
            self._process.join(1.0)
        code = self._process.exitcode if self._process is not None else None
        released = self._release_motor()
        self.outcome = Outcome.FAULTED
        self.reason = death_reason(code, self._watch.hung_for_s, self._loop_ended) + released
        last = self._rows.last
        tick = last[0] if last else 0
        t = last[1] if last else 0.0
        self.events.put(Event(EventKind.SAFETY_TRIP, tick, t, self.reason))
        data = {"status": str(self.outcome), "timing": dict(self._timing), "dropped_samples": self.dropped_samples}
        self.events.put(Event(EventKind.END, tick, t, self.reason, data))

    def _finish(self) -> None:
        with self._send_lock:  # no command is being written to the pipe as it closes
            for conn in (self._cmd_send, self._evt_recv):
                if conn is not None:
                    with contextlib.suppress(OSError):
                        conn.close()
        self._state = LoopState.FINISHED
        self.finished.set()
        if self._on_finish is not None:
            assert self.outcome is not None
            self._on_finish(self.outcome, self.reason)
