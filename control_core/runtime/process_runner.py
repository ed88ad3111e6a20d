"""The control loop in a child process of its own, behind the same interface.

Inside a server process the loop thread shares the interpreter lock with the web
server, the viewer and the recorder. A thread of normal priority that holds the lock
and is then preempted (by a browser, a compiler, anything else on a 2-core machine)
stalls the real-time thread behind it; measured in the server with a browser attached:
hundreds of missed ticks and streaks of tens of milliseconds. In a child process the
loop thread has the interpreter to itself and its SCHED_FIFO priority works as meant.

:class:`ProcessSessionRunner` offers what :class:`SessionRunner` offers to a server
(start, stop, estop, fault, new limits, snapshot, timing, samples and events queues,
``finished``, status and reason). Inside the child, an ordinary :class:`SessionRunner`
runs with:

- samples written into a shared-memory ring (no pickling, no extra thread): one row of
  :data:`SAMPLE_FIELDS` per tick and a write counter, read in the parent by a reader
  thread that feeds the bounded samples queue;
- events and timing figures sent over a pipe (rare, small);
- commands received over another pipe by the child's main thread;
- an e-stop flag in shared memory, checked by the loop at every tick, so an e-stop
  does not wait for any thread of either process to be scheduled.

The actuator is built in the child from its backend name and options (a CAN bus or an
emulated motor cannot cross a process boundary). If the parent dies, the child sees
its command pipe close and e-stops; if the child dies, or hangs (no tick for
``hang_timeout_s``; it is then killed), the parent releases the motor
from a connection of its own when the backend's motor outlives the child (``can``: the
firmware keeps applying the last command; see
:func:`~control_core.actuators.registry.release_actuator`) and ends the session as
faulted, the release's outcome in the reason. The loop code is the same in both runners.
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing
import multiprocessing.connection
import queue
import threading
import time
from collections.abc import Callable
from multiprocessing.sharedctypes import Synchronized
from typing import Any

import numpy as np

from control_core.actuators.registry import release_actuator
from control_core.controllers import GainLimits
from control_core.runtime.runner import RunConfig, SessionRunner, StartRefusedError
from control_core.runtime.telemetry import (
    SAMPLE_FIELDS,
    Event,
    EventKind,
    Sample,
    SampleFlag,
    SessionStatus,
    snapshot_dict,
)
from control_core.runtime.timing import TimingStats
from control_core.safety import SafetyLimits
from control_core.validation import require_positive

_log = logging.getLogger(__name__)

RING_ROWS = 65536
"""Ticks the shared ring holds (65 s at 1 kHz) before the parent must have read them."""

N_FIELDS = len(SAMPLE_FIELDS)
TIMING_EVERY_S = 0.5
START_TIMEOUT_S = 30.0
ESTOP_REASON_BYTES = 256
HANG_TIMEOUT_S = 0.5
"""Default for ``hang_timeout_s``: five times the longest host stall measured here (~0.1 s)."""
KILL_WAIT_S = 2.0
"""Longest the parent waits for a killed child's pipe to close before it ends the session."""
TEARDOWN_TIMEOUT_S = 10.0
"""Default for ``teardown_timeout_s``: longest the child may take, after its last tick, to
stop the actuator and report the end (a CAN bus shutdown, a trace file flushed: its
writer is given 5 s)."""


def _row_sample(row: list[float]) -> Sample:
    """A ring row (all float64) as the loop's sample tuple (tick and flags as ints)."""
    return (int(row[0]), *row[1:11], int(row[11]))  # type: ignore[return-value]


class _RingWriter:
    """Child side of the sample ring; ``put_nowait`` as the loop expects of a queue."""

    def __init__(self, buffer: Any, counter: Synchronized[int]) -> None:
        self._ring = np.frombuffer(buffer, dtype=np.float64).reshape(RING_ROWS, N_FIELDS)
        self._counter = counter
        self._n = 0

    def put_nowait(self, item: Sample, /) -> None:
        self._ring[self._n % RING_ROWS] = item
        self._n += 1
        # The row is complete before the counter says so (single writer).
        self._counter.value = self._n


class _PipeEvents:
    """Child side of the event pipe; ``put`` as the loop expects of a queue."""

    def __init__(self, conn: multiprocessing.connection.Connection) -> None:
        self._conn = conn
        self._lock = threading.Lock()

    def put(self, item: Event, /) -> None:
        self.send(("event", item))

    def send(self, message: tuple[Any, ...]) -> None:
        with self._lock, contextlib.suppress(OSError):
            self._conn.send(message)


def _child_main(
    backend: str,
    backend_options: dict[str, Any],
    config: RunConfig,
    commands: multiprocessing.connection.Connection,
    events: multiprocessing.connection.Connection,
    ring_buffer: Any,
    ring_counter: Synchronized[int],
    estop_flag: Synchronized[int],
    estop_text: Any,
) -> None:
    """Entry point of the control process."""
    from control_core.actuators.registry import create_actuator

    out = _PipeEvents(events)
    try:
        actuator = create_actuator(backend, **backend_options)
    except Exception as exc:
        out.send(("refused", f"actuator {backend!r} could not be created: {exc}"))
        return
    runner = SessionRunner(
        actuator,
        config,
        sample_queue=_RingWriter(ring_buffer, ring_counter),
        event_queue=out,
        estop_flag=estop_flag,
        estop_reason=lambda: bytes(estop_text).rstrip(b"\0").decode("utf-8", "replace"),
        on_loop_end=lambda: out.send(("loop_ended",)),
    )
    try:
        reading = runner.start()
    except StartRefusedError as exc:
        out.send(("refused", str(exc)))
        return
    out.send(("started", reading.angle_rad))
    next_timing = time.monotonic() + TIMING_EVERY_S
    while not runner.finished.is_set():
        try:
            if commands.poll(0.05):
                name, arg = commands.recv()
                if name == "stop":
                    runner.stop(arg)
                elif name == "estop":
                    runner.estop(arg)
                elif name == "fault":
                    runner.fault(arg)
                elif name == "safety_limits":
                    runner.update_safety_limits(arg)
                elif name == "gain_limits":
                    runner.update_gain_limits(arg)
        except (EOFError, OSError):
            runner.estop("lost the connection to the server process")
            runner.join(5.0)
            break
        now = time.monotonic()
        if now >= next_timing:
            out.send(("timing", runner.timing().as_dict()))
            next_timing = now + TIMING_EVERY_S
    runner.join(10.0)
    out.send(("timing", runner.timing().as_dict()))
    out.send(("done", runner.status.value, runner.reason))


class ProcessSessionRunner:
    """A session's control loop running in a child process.

    Args:
        backend: Registry name of the actuator backend (built in the child).
        backend_options: Keyword options of the backend's factory (picklable).
        config: What to run.
        sample_queue: Where per-tick samples go (bounded; created when None).
        event_queue: Where events go (created when None).
        on_finish: Called (from the reader thread) with the final status and reason.
        hang_timeout_s: A running control process that writes no tick for this long is
            taken as hung: it is killed and its motor released, as if it had died. Once
            its loop has ended, stopping the actuator may take up to ``teardown_timeout_s``
            after the last tick instead.
        teardown_timeout_s: See ``hang_timeout_s``.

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
        on_finish: Callable[[SessionStatus, str], None] | None = None,
        hang_timeout_s: float = HANG_TIMEOUT_S,
        teardown_timeout_s: float = TEARDOWN_TIMEOUT_S,
    ) -> None:
        require_positive("hang_timeout_s", hang_timeout_s)
        require_positive("teardown_timeout_s", teardown_timeout_s)
        self.hang_timeout_s = hang_timeout_s
        self.teardown_timeout_s = teardown_timeout_s
        self.backend = backend
        self.backend_options = dict(backend_options)
        self.config = config
        self.samples: queue.Queue[Sample] = sample_queue if sample_queue is not None else queue.Queue(maxsize=60000)
        self.events: queue.Queue[Event] = event_queue if event_queue is not None else queue.Queue()
        self._on_finish = on_finish
        self._ctx = multiprocessing.get_context("spawn")
        self._ring_buffer = self._ctx.RawArray("d", RING_ROWS * N_FIELDS)
        self._ring = np.frombuffer(self._ring_buffer, dtype=np.float64).reshape(RING_ROWS, N_FIELDS)
        self._ring_counter: Synchronized[int] = self._ctx.Value("q", 0, lock=False)
        self._estop_flag: Synchronized[int] = self._ctx.Value("i", 0, lock=False)
        self._estop_text = self._ctx.RawArray("c", ESTOP_REASON_BYTES)
        self._cmd_send: multiprocessing.connection.Connection | None = None
        self._evt_recv: multiprocessing.connection.Connection | None = None
        self._process: multiprocessing.process.BaseProcess | None = None
        self._reader: threading.Thread | None = None
        self._send_lock = threading.Lock()
        self._state = "idle"
        self._safety = config.safety
        self._timing: dict[str, Any] = {}
        self._read_n = 0
        self._last_row: Sample | None = None
        self.status = SessionStatus.RUNNING
        self.reason = ""
        self.dropped_samples = 0
        self.start_angle_rad = float("nan")
        self._hung_for_s: float | None = None
        self._loop_ended = False
        self.motor_released: bool | None = None
        """After the child died: whether the motor confirmed its release (None: not needed)."""
        self.finished = threading.Event()

    # ----- lifecycle ----------------------------------------------------------------

    def start(self) -> float:
        """Start the control process; returns the measured start angle.

        Raises:
            StartRefusedError: The child could not build or start the actuator, or the
                start was refused (angle outside the range of motion, ...).
        """
        if self._state != "idle":
            raise StartRefusedError("this runner has already been started")
        cmd_recv, cmd_send = self._ctx.Pipe(duplex=False)
        evt_recv, evt_send = self._ctx.Pipe(duplex=False)
        proc = self._ctx.Process(
            target=_child_main,
            name="orthosis-control",
            args=(
                self.backend,
                self.backend_options,
                self.config,
                cmd_recv,
                evt_send,
                self._ring_buffer,
                self._ring_counter,
                self._estop_flag,
                self._estop_text,
            ),
            daemon=True,
        )
        proc.start()
        cmd_recv.close()
        evt_send.close()
        self._process, self._cmd_send, self._evt_recv = proc, cmd_send, evt_recv
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not evt_recv.poll(min(remaining, 0.1)):
                if not proc.is_alive() or remaining <= 0:
                    released = self._abandon(kill=True)
                    raise StartRefusedError(f"the control process did not start{released}")
                continue
            try:
                message = evt_recv.recv()
            except (EOFError, OSError):
                released = self._abandon(kill=True)
                raise StartRefusedError(f"the control process ended while starting{released}") from None
            if message[0] == "started":
                self.start_angle_rad = float(message[1])
                break
            if message[0] == "refused":
                self._abandon(kill=False)
                raise StartRefusedError(str(message[1]))
            self._handle(message)
        self._state = "running"
        self._reader = threading.Thread(target=self._read_loop, name="control-process-reader", daemon=True)
        self._reader.start()
        return self.start_angle_rad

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
        self._state = "finished"
        return released

    # ----- commands -----------------------------------------------------------------

    def _send(self, name: str, arg: Any) -> None:
        conn = self._cmd_send
        if conn is None or self.finished.is_set():
            return
        with self._send_lock, contextlib.suppress(OSError):
            conn.send((name, arg))

    def stop(self, reason: str = "stopped by operator") -> None:
        """End the session through the safe stop, status ``stopped``."""
        self._send("stop", reason)

    def estop(self, reason: str = "e-stop") -> None:
        """Emergency stop: the loop sees the shared flag at its next tick."""
        if not self._estop_flag.value:
            # The reason is in place before the flag that makes the loop read it.
            self._estop_text.raw = reason.encode("utf-8")[: ESTOP_REASON_BYTES - 1].ljust(ESTOP_REASON_BYTES, b"\0")
            self._estop_flag.value = 1
        self._send("estop", reason)

    def fault(self, reason: str) -> None:
        """Trip the supervisor from outside (e.g. the recorder failed)."""
        self._send("fault", reason)

    def update_safety_limits(self, limits: SafetyLimits) -> None:
        """Replace the supervisor's limits at the next tick (recorded as an event)."""
        self._safety = limits
        self._send("safety_limits", limits)

    def update_gain_limits(self, limits: GainLimits) -> None:
        """Replace the controller's gain limits at the next tick (recorded as an event)."""
        self._send("gain_limits", limits)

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
        return self._state in ("running", "stopping")

    @property
    def safety_limits(self) -> SafetyLimits:
        """The limits last sent to the supervisor."""
        return self._safety

    def timing(self) -> TimingStats:
        """The loop's timing statistics as last reported by the child (twice a second).

        ``ticks`` is always current: it is the ring's write counter.
        """
        t = self._timing
        ticks = int(self._ring_counter.value)
        if not t:
            return TimingStats(ticks, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, self.config.period_s, False)
        return TimingStats(**{**t, "ticks": max(int(t["ticks"]), ticks)})

    def snapshot(self) -> dict[str, Any]:
        """The latest tick's state and the loop state (same keys as SessionRunner's)."""
        return snapshot_dict(self._state, self.status.value, self.reason, self._latest_row(), self.dropped_samples)

    def _latest_row(self) -> Sample | None:
        n = self._ring_counter.value
        if n == 0:
            return None
        row = self._ring[(n - 1) % RING_ROWS].tolist()
        if int(row[0]) != n - 1:
            # Being overwritten right now; the reader's last row is as good.
            return self._last_row
        return _row_sample(row)

    # ----- the reader thread ----------------------------------------------------------

    def _drain_ring(self) -> None:
        n = self._ring_counter.value
        start = self._read_n
        if n - start > RING_ROWS:
            lost = n - start - RING_ROWS
            self.dropped_samples += lost
            start = n - RING_ROWS
        if n == start:
            return
        idx = np.arange(start, n) % RING_ROWS
        rows = self._ring[idx].tolist()
        put = self.samples.put_nowait
        full = False
        sample: Sample | None = None
        for r in rows:
            sample = _row_sample(r)
            try:
                put(sample)
            except queue.Full:
                self.dropped_samples += 1
                full = True
        if sample is not None:
            self._last_row = sample
            if sample[11] & SampleFlag.SAFE_STOP and self._state == "running":
                self._state = "stopping"
        if full:
            self.events.put(Event(EventKind.QUEUE_OVERFLOW, int(rows[-1][0]), rows[-1][1], "sample queue full"))
        self._read_n = n

    def _handle(self, message: tuple[Any, ...]) -> None:
        kind = message[0]
        if kind == "event":
            event: Event = message[1]
            if event.kind == EventKind.END:
                # Every sample the child wrote precedes its END: hand them over first.
                self._drain_ring()
                status = SessionStatus(event.data.get("status", SessionStatus.FAULTED))
                self.status, self.reason = status, event.reason
                data = dict(event.data)
                data["dropped_samples"] = data.get("dropped_samples", 0) + self.dropped_samples
                event = Event(event.kind, event.tick, event.t_s, event.reason, data, event.wall_time_s)
                self._timing = {k: v for k, v in data.get("timing", self._timing).items()}
            elif event.kind in (EventKind.SAFETY_TRIP, EventKind.ESTOP):
                self.status, self.reason = SessionStatus.FAULTED, event.reason
            elif event.kind == EventKind.STOP:
                self.status, self.reason = SessionStatus.STOPPED, event.reason
            self.events.put(event)
        elif kind == "timing":
            self._timing = dict(message[1])
        elif kind == "loop_ended":
            self._loop_ended = True

    def _read_loop(self) -> None:
        conn = self._evt_recv
        assert conn is not None
        ended = False
        last_n, last_tick_s = self._read_n, time.monotonic()
        killed_s = math.inf
        try:
            while not ended:
                try:
                    ready = conn.poll(0.01)
                    while ready:
                        message = conn.recv()
                        if message[0] == "done":
                            ended = True
                            break
                        self._handle(message)
                        if message[0] == "event" and message[1].kind == EventKind.END:
                            ended = True
                        ready = conn.poll(0)
                except (EOFError, OSError):
                    self._child_died()
                    return
                self._drain_ring()
                now_s = time.monotonic()
                if ended:
                    break
                if self._read_n != last_n:
                    last_n, last_tick_s = self._read_n, now_s
                elif self._hung_for_s is None:
                    limit_s = self.teardown_timeout_s if self._loop_ended else self.hang_timeout_s
                    # The counter is read again: this thread may itself have been held up
                    # between the drain and the clock.
                    if now_s - last_tick_s > limit_s and self._ring_counter.value == last_n:
                        self._kill_hung(now_s - last_tick_s)  # the pipe then reads EOF: _child_died
                        killed_s = now_s
                elif now_s - killed_s > KILL_WAIT_S:
                    # Killed, yet the pipe is still open (a child stuck in the kernel, which
                    # SIGKILL waits on): end the session and release the motor regardless.
                    self._child_died()
                    return
        finally:
            if self._process is not None:
                self._process.join(5.0)
            self._finish()

    def _kill_hung(self, silent_s: float) -> None:
        self._hung_for_s = silent_s
        _log.error("control process wrote no tick for %.2f s: killing it", silent_s)
        if self._process is not None:
            with contextlib.suppress(OSError, ValueError):
                self._process.kill()

    def _release_motor(self) -> str:
        """Release the motor after the child died; what happened, for the reason."""
        try:
            released = release_actuator(self.backend, **self.backend_options)
        except Exception:
            _log.exception("releasing the %s motor failed", self.backend)
            released = False
        if released is None:
            return ""
        self.motor_released = released
        return "; motor released" if released else "; the motor did not confirm the release"

    def _child_died(self) -> None:
        self._drain_ring()
        self._state = "stopping"
        if self._process is not None:
            self._process.join(1.0)
        code = self._process.exitcode if self._process is not None else None
        released = self._release_motor()
        self.status = SessionStatus.FAULTED
        if self._hung_for_s is not None and self._loop_ended:
            what = (
                f"the control process was still stopping the actuator {self._hung_for_s:.1f} s after its"
                " last tick and was killed"
            )
        elif self._hung_for_s is not None:
            what = f"the control process stopped responding (no tick for {self._hung_for_s:.2f} s) and was killed"
        else:
            what = f"the control process ended unexpectedly (exit code {code})"
        self.reason = what + released
        tick = self._last_row[0] if self._last_row else 0
        t = self._last_row[1] if self._last_row else 0.0
        self.events.put(Event(EventKind.SAFETY_TRIP, tick, t, self.reason))
        self.events.put(
            Event(
                EventKind.END,
                tick,
                t,
                self.reason,
                {"status": self.status.value, "timing": dict(self._timing), "dropped_samples": self.dropped_samples},
            )
        )

    def _finish(self) -> None:
        with self._send_lock:  # no command is being written to the pipe as it closes
            for conn in (self._cmd_send, self._evt_recv):
                if conn is not None:
                    with contextlib.suppress(OSError):
                        conn.close()
        self._state = "finished"
        self.finished.set()
        if self._on_finish is not None:
            self._on_finish(self.status, self.reason)

    @property
    def child_pid(self) -> int | None:
        """Process id of the control process (None before start)."""
        return self._process.pid if self._process is not None else None
