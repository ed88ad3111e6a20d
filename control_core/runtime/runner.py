"""The fixed-rate control loop: read -> exercise -> supervisor -> write.

:class:`SessionRunner` owns one actuator for one session and runs it in a loop thread
at a fixed period on absolute deadlines (:class:`~control_core.runtime.timing.DeadlinePacer`).
No signal handlers are installed: the runner works when started from any thread.

**Start.** :meth:`SessionRunner.start` starts the loop thread and waits until it has
opened the actuator (a refusal, e.g. an angle outside the range of motion, is raised to
the caller). The thread does its slow set-up first (a quiet heap, real-time priority),
then enables the motor and sends the first command at once: nothing moves the leg
unattended in between. Tick 0 uses the reading the motor gave when it was enabled (it
is fresh, and its age is checked like any other).

**Exercise.** What runs between the reading and the supervisor is the session's
exercise (:mod:`control_core.runtime.exercise`): a trajectory tracked by a control law
(faded in from the measured angle, the law's torque authority faded in over
``authority_fade_s``), or the pendulum test's phases
(:mod:`control_core.runtime.pendulum_exercise`). The law sees its samples on the loop's
schedule, one period apart (:mod:`control_core.runtime.sample_clock`); a stale reading
holds the last output (flag ``HELD_OUTPUT``), and the supervisor's feedback timeout
bounds how long.

**Ending.** When the exercise is over (it completed, or an operator stopped it) the leg
is wound down under control (:mod:`control_core.wind_down`): brought to its resting
posture, held, then its torque released gradually; only then is the motor disabled.
An ending that begins below full authority (a stop during a fade-in or the pendulum
test's return) takes it back at the fade-in's pace. A stop while the leg swings
freely (the pendulum test's release) takes the supervisor's safe stop instead of a
controlled move, as faults and the e-stop do. The outcome says which: ``completed``,
``stopped``, ``estopped`` or ``faulted``.

The loop never waits on anything outside it: samples go to a bounded queue with
``put_nowait`` (a full queue is counted and reported, never waited on); the latest
state is one tuple reference (:meth:`snapshot`); commands arrive through a
``SimpleQueue`` and the e-stop through a signal read at every tick.
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Callable
from typing import Any

from control_core.actuators.base import Actuator, ActuatorError, ActuatorReading
from control_core.contract import EventKind, Outcome
from control_core.realtime import request_realtime_priority
from control_core.reflex import reflex_init
from control_core.runtime.commands import Command, EstopSignal
from control_core.runtime.config import RunConfig
from control_core.runtime.interface import CommandMethods, LoopState, StartRefusedError
from control_core.runtime.loop_core import LoopCore, make_exercise
from control_core.runtime.sinks import EventSink, SampleSink
from control_core.runtime.snapshot import snapshot_dict
from control_core.runtime.tick_memory import TickMemory
from control_core.runtime.timebase import REAL_TIME, TimeBase
from control_core.runtime.timing import TimingStats, freeze_heap, set_switch_interval
from control_core.safety import SafetyLimits

__all__ = ["RunConfig", "SessionRunner", "StartRefusedError", "make_exercise"]

START_TIMEOUT_S = 30.0
"""Longest :meth:`SessionRunner.start` waits for the loop thread to enable the actuator."""


class SessionRunner(LoopCore, CommandMethods):
    """Runs one session's control loop in a background thread.

    Args:
        actuator: The backend, not yet started; the runner owns it from now on.
        config: What to run.
        sample_queue: Where per-tick samples go (bounded; created when None). Any
            object with a non-blocking ``put_nowait`` that raises ``queue.Full`` will do.
        event_queue: Where events go (unbounded; created when None).
        estop: The e-stop signal read at every tick (a shared one when another process
            raises it); a local one when None.
        timebase: The loop's clock and how it waits: the machine's, or virtual time
            (:class:`~control_core.runtime.timebase.VirtualTime`; give the actuator the
            same clock).
        on_finish: Called from the loop thread with the outcome and reason.
        on_loop_end: Called from the loop thread after the last tick and the final zero
            torque, before the actuator is stopped (which may take a while: a bus
            shutdown, a trace flush).

    Concurrency: :meth:`stop`, :meth:`estop`, :meth:`fault`, :meth:`submit`,
    :meth:`update_safety_limits`, :meth:`update_gain_limits`, :meth:`snapshot` and
    :meth:`timing` may be called from any thread; they take effect at the next tick.
    """

    def __init__(
        self,
        actuator: Actuator,
        config: RunConfig,
        *,
        sample_queue: SampleSink | None = None,
        event_queue: EventSink | None = None,
        estop: EstopSignal | None = None,
        timebase: TimeBase = REAL_TIME,
        on_finish: Callable[[Outcome, str], None] | None = None,
        on_loop_end: Callable[[], None] | None = None,
    ) -> None:
        super().__init__(
            actuator, config, sample_queue=sample_queue, event_queue=event_queue, estop=estop, timebase=timebase
        )
        self._on_finish = on_finish
        self._on_loop_end = on_loop_end
        self._safety_limits = config.safety
        self._thread: threading.Thread | None = None
        self._opened = threading.Event()
        self._refusal: str | None = None
        self.end_tick = -1
        self.first_command_delay_s = math.nan
        """Time from the motor being enabled to the first command (the leg is unattended then)."""
        self.finished = threading.Event()

    # ----- control from other threads -------------------------------------------------

    def start(self) -> float:
        """Start the loop thread, which enables the actuator; returns the measured start angle.

        Raises:
            StartRefusedError: The actuator could not start, or the measured angle is
                outside the range of motion, or the faded trajectory breaks a limit.
        """
        if self._state != LoopState.IDLE or self._thread is not None:
            raise StartRefusedError("this runner has already been started")
        self._thread = threading.Thread(target=self._run, name="control-loop", daemon=True)
        self._thread.start()
        if not self._opened.wait(START_TIMEOUT_S):
            self._estop.raise_estop("the actuator did not start in time")
            raise StartRefusedError(f"the actuator did not start within {START_TIMEOUT_S:g} s")
        if self._refusal is not None:
            raise StartRefusedError(self._refusal)
        return self.start_angle_rad

    def submit(self, command: Command) -> None:
        """Queue a command for the next tick."""
        if isinstance(command.limits, SafetyLimits):
            self._safety_limits = command.limits
        self._commands.put(command)

    def estop(self, reason: str = "e-stop") -> None:
        """Emergency stop: acts at the next tick (short safe stop), outcome ``estopped``."""
        self._estop.raise_estop(reason)

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the loop thread to end; True when it has."""
        if self._thread is not None:
            self._thread.join(timeout_s)
        return self.finished.is_set()

    @property
    def state(self) -> str:
        """``idle``, ``running``, ``stopping`` or ``finished``."""
        return self._state

    @property
    def running(self) -> bool:
        """True while the loop thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def safety_limits(self) -> SafetyLimits:
        """The limits last given: enforced from the next tick at the latest."""
        return self._safety_limits

    def timing(self) -> TimingStats:
        """The loop's timing statistics so far."""
        return self.pacer.stats()

    def snapshot(self) -> dict[str, Any]:
        """The latest tick's state (angles, torque, gains, flags) and the loop state."""
        reason = self.reason or self.supervisor.reason
        status = str(self.outcome) if self.outcome is not None else "running"
        return snapshot_dict(self._state, status, reason, self._snapshot, self.dropped_samples, self.exercise_end_t_s)

    # ----- the loop thread: start and end ---------------------------------------------

    def _prepare(self) -> None:
        """Loop-thread set-up before the motor is enabled: switch interval, heap, priority."""
        set_switch_interval()
        freeze_heap()
        if self.config.realtime_priority:
            self.pacer.realtime_priority = request_realtime_priority()

    def _open_actuator(self) -> ActuatorReading:
        """Enable the actuator and check its first reading; refusals raise StartRefusedError."""
        try:
            reading = self.actuator.start()
        except ActuatorError as exc:
            self.actuator.stop()
            raise StartRefusedError(f"actuator did not start: {exc}") from exc
        refusal = self.supervisor.start_check(reading.angle_rad)
        if refusal is not None:
            self.actuator.stop()
            raise StartRefusedError(refusal)
        try:
            self.exercise.open(reading.angle_rad, self.config.safety)
        except ValueError as exc:
            self.actuator.stop()
            raise StartRefusedError(str(exc)) from exc
        return reading

    def _begin(self) -> bool:
        """Set up and enable the actuator; tells :meth:`start` how it went."""
        try:
            self._prepare()
            reading = self._open_actuator()
        except StartRefusedError as exc:
            self._refusal = str(exc)  # nothing ran: the state stays idle
            self._opened.set()
            self.finished.set()
            return False
        self._first_reading = reading
        self.start_angle_rad = reading.angle_rad
        self._state = LoopState.RUNNING
        self._opened.set()
        return True

    def _emit_start(self) -> None:
        self._emit(
            EventKind.START,
            0,
            0.0,
            "session started",
            start_angle_rad=self.start_angle_rad,
            realtime_priority=self.pacer.realtime_priority,
            period_s=self.config.period_s,
            first_command_delay_s=self.first_command_delay_s,
        )

    def _run(self) -> None:
        if not self._begin():
            return
        opened_s = self._clock()
        period = self.config.period_s
        pacer = self.pacer
        reflex = self.config.reflex
        rstate = reflex_init(reflex, period) if reflex is not None else None
        loop = TickMemory(period, wall_clock=self.actuator.samples_on_wall_clock, reflex=rstate)
        self._loop = loop
        pacer.start()
        try:
            while True:
                pacer.wait()
                loop.now = self._clock()
                loop.t = loop.clock.begin_tick(loop.tick, pacer.missed_ticks)
                done = self._tick(loop)
                if loop.tick == 0:
                    self.first_command_delay_s = self._clock() - opened_s
                    self._emit_start()
                loop.tick += 1
                if done:
                    break
        except Exception as exc:  # the loop must always end with the motor off
            error = f"control loop error: {type(exc).__name__}: {exc}"
            # A fault or e-stop already under way keeps its reason: it is the cause.
            if not (self.supervisor.tripped and self.outcome in (Outcome.FAULTED, Outcome.ESTOPPED)):
                self.outcome = Outcome.FAULTED
                self.reason = error
            self._emit(EventKind.SAFETY_TRIP, loop.tick, loop.tick * period, error)
        finally:
            self._shut_down(loop.tick)

    def _shut_down(self, ticks: int) -> None:
        """Motor to zero and out of its active mode, whatever happened; then END."""
        period = self.config.period_s
        # Timing of the loop itself, before the actuator's shutdown takes its time.
        self.pacer.finish()
        timing = self.pacer.stats().as_dict()
        # A failure here must not kill the thread before END is sent.
        with contextlib.suppress(Exception):
            self.actuator.write(0.0)
        if self._on_loop_end is not None:
            with contextlib.suppress(Exception):
                self._on_loop_end()
        try:
            self.actuator.stop()
        except Exception as exc:
            self.reason = f"{self.reason}; actuator stop failed: {exc}"
        if self.outcome is None:
            self.outcome = Outcome.FAULTED
        self.end_tick = ticks - 1
        self._state = LoopState.FINISHED
        last = max(ticks - 1, 0)
        self._emit(
            EventKind.END,
            last,
            last * period,
            self.reason,
            status=str(self.outcome),
            timing=timing,
            dropped_samples=self.dropped_samples,
            stalls_ridden=self.stalls_ridden,
            worst_stall_ms=round(1000 * self.worst_stall_s, 2),
            ticks=ticks,
        )
        self.finished.set()
        if self._on_finish is not None:
            self._on_finish(self.outcome, self.reason)
