"""The fixed-rate control loop: read -> target -> controller -> supervisor -> write.

:class:`SessionRunner` owns one actuator for one session and runs it in a loop thread
at a fixed period on absolute deadlines (:class:`~control_core.runtime.timing.DeadlinePacer`).
No signal handlers are installed: the runner works when started from any thread.

**Start.** :meth:`SessionRunner.start` starts the loop thread and waits until it has
opened the actuator (a refusal, e.g. an angle outside the range of motion, is raised to
the caller). The thread does its slow set-up first (a quiet heap, real-time priority),
then enables the motor and sends the first command at once: nothing moves the leg
unattended in between. Tick 0 uses the reading the motor gave when it was enabled (it
is fresh, and its age is checked like any other); the trajectory fades in from that
angle, and the law's torque authority fades in over ``authority_fade_s``.

**Sample time.** The law sees its samples on the loop's schedule, one period apart: a
motor's sample taken late (the command it answers went out late) is moved back along
the measured velocity, and after a skipped deadline the session time follows the
schedule, see :mod:`control_core.runtime.sample_clock`. A stale reading (no new sample)
does not step the law at all: its last output is held (flag ``HELD_OUTPUT``); the next
fresh sample steps it once per period missed, on angles interpolated from the last
sample, so a reply gap neither kicks the torque nor winds up the integral. The
supervisor's feedback timeout bounds how long an output is held.

**Ending.** When the exercise is over (the trajectory completed, or an operator stopped
it) the leg is wound down under control (:mod:`control_core.wind_down`): brought to its
resting posture, held, then its torque released gradually; only then is the motor
disabled. Faults and the e-stop take the supervisor's one safe stop instead. The
outcome says which: ``completed``, ``stopped``, ``estopped`` or ``faulted``.

The loop never waits on anything outside it: samples go to a bounded queue with
``put_nowait`` (a full queue is counted and reported, never waited on); the latest
state is one tuple reference (:meth:`snapshot`); commands arrive through a
``SimpleQueue`` and the e-stop through a signal read at every tick.
"""

from __future__ import annotations

import contextlib
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import asdict
from typing import Any, Protocol

from control_core.actuators.base import Actuator, ActuatorError, ActuatorReading
from control_core.contract import Event, EventKind, Outcome, Sample, SampleFlag, gain_limit_names
from control_core.controllers import Controller, ControllerOutput, GainLimits
from control_core.runtime.commands import Command, CommandKind, EstopSignal, LocalEstop
from control_core.runtime.config import RunConfig
from control_core.runtime.interface import CommandMethods, LoopState, StartRefusedError
from control_core.runtime.sample_clock import SampleClock
from control_core.runtime.snapshot import snapshot_dict
from control_core.runtime.timing import (
    DeadlinePacer,
    TimingStats,
    freeze_heap,
    request_realtime_priority,
    set_switch_interval,
)
from control_core.safety import SafetyLimits, SafetySupervisor
from control_core.trajectories import FadeIn, check_trajectory
from control_core.validation import ParameterError
from control_core.wearer import WearerState, wearer_step
from control_core.wind_down import WindDown, WindDownParams, authority_fade_in, plan_wind_down

__all__ = ["RunConfig", "SessionRunner", "StartRefusedError"]

START_TIMEOUT_S = 30.0
"""Longest :meth:`SessionRunner.start` waits for the loop thread to enable the actuator."""


class SampleSink(Protocol):
    """Where the loop puts each tick's sample: never blocks, raises ``queue.Full`` when full."""

    def put_nowait(self, item: Sample, /) -> None: ...


class EventSink(Protocol):
    """Where the loop puts events (rare; must not block for long)."""

    def put(self, item: Event, /) -> None: ...


class _Tick:
    """What the loop carries from one tick to the next (one thread uses it)."""

    __slots__ = (
        "clock",
        "ending",
        "ending_t0",
        "gain_limit_active",
        "last_tau",
        "law_q",
        "now",
        "out",
        "overflowing",
        "t",
        "tick",
        "wstate",
    )

    def __init__(self, period_s: float, *, wall_clock: bool) -> None:
        self.clock = SampleClock(period_s, wall_clock=wall_clock)
        self.tick = 0
        self.t = 0.0
        self.now = 0.0
        self.last_tau = 0.0
        self.law_q = math.nan
        self.gain_limit_active = 0
        self.overflowing = False
        self.wstate = WearerState(0.0)
        self.out: ControllerOutput | None = None
        self.ending: WindDown | None = None
        self.ending_t0 = 0.0


class SessionRunner(CommandMethods):
    """Runs one session's control loop in a background thread.

    Args:
        actuator: The backend, not yet started; the runner owns it from now on.
        config: What to run.
        sample_queue: Where per-tick samples go (bounded; created when None). Any
            object with a non-blocking ``put_nowait`` that raises ``queue.Full`` will do.
        event_queue: Where events go (unbounded; created when None).
        estop: The e-stop signal read at every tick (a shared one when another process
            raises it); a local one when None.
        clock: Monotonic clock.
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
        clock: Callable[[], float] = time.monotonic,
        on_finish: Callable[[Outcome, str], None] | None = None,
        on_loop_end: Callable[[], None] | None = None,
    ) -> None:
        self.actuator = actuator
        self.config = config
        self.samples: Any = sample_queue if sample_queue is not None else queue.Queue(maxsize=60000)
        self.events: Any = event_queue if event_queue is not None else queue.Queue()
        self._estop: EstopSignal = estop if estop is not None else LocalEstop()
        self._clock = clock
        self._on_finish = on_finish
        self._on_loop_end = on_loop_end
        self._commands: queue.SimpleQueue[Command] = queue.SimpleQueue()
        self.pacer = DeadlinePacer(config.period_s, clock=clock)
        self.supervisor = SafetySupervisor(config.safety, fault_name=actuator.fault_name)
        self._safety_limits = config.safety
        self.controller = Controller(config.controller)
        self._thread: threading.Thread | None = None
        self._state = LoopState.IDLE
        self._snapshot: Sample | None = None
        self._opened = threading.Event()
        self._refusal: str | None = None
        self._first_reading: ActuatorReading | None = None
        self.outcome: Outcome | None = None
        self.reason = ""
        self.dropped_samples = 0
        self.end_tick = -1
        self.first_command_delay_s = math.nan
        """Time from the motor being enabled to the first command (the leg is unattended then)."""
        self.finished = threading.Event()
        self.trajectory: FadeIn | None = None
        self.start_angle_rad = math.nan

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
        return snapshot_dict(self._state, status, reason, self._snapshot, self.dropped_samples)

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
        lim = self.config.safety
        traj = FadeIn(self.config.trajectory, reading.angle_rad, self.config.fade_in_s)
        try:
            check_trajectory(traj, lim.rom_min_rad, lim.rom_max_rad, lim.velocity_limit_rad_s)
        except ValueError as exc:
            self.actuator.stop()
            raise StartRefusedError(str(exc)) from exc
        self.trajectory = traj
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

    def _emit(self, kind: EventKind, tick: int, t_s: float, reason: str = "", **data: Any) -> None:
        self.events.put(Event(kind=kind, tick=tick, t_s=t_s, reason=reason, data=data))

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

    def _trip(self, loop: _Tick, reason: str, outcome: Outcome, kind: EventKind | None) -> None:
        """Start the safe stop for ``reason``; the first reason and outcome stay."""
        if self.supervisor.trip(reason, loop.now, loop.last_tau):
            self.outcome = outcome
            self.reason = reason
            if kind is not None:
                self._emit(kind, loop.tick, loop.t, reason)

    def _begin_ending(self, loop: _Tick, outcome: Outcome, reason: str) -> None:
        """The exercise is over: plan the wind-down from the target's angle and speed now."""
        traj = self.trajectory
        assert traj is not None
        limits = self.supervisor.limits
        rom = (limits.rom_min_rad, limits.rom_max_rad)
        params = self.config.wind_down or WindDownParams()
        try:
            ending = plan_wind_down(params, traj.position(loop.t), traj.velocity(loop.t), rom, self.start_angle_rad)
        except ParameterError as exc:
            self._trip(loop, f"cannot wind down: {exc}", Outcome.FAULTED, EventKind.SAFETY_TRIP)
            return
        loop.ending, loop.ending_t0 = ending, loop.t
        self.outcome, self.reason = outcome, reason
        self._state = LoopState.STOPPING
        self._emit(
            EventKind.WIND_DOWN,
            loop.tick,
            loop.t,
            f"{reason}: bringing the leg to rest at {ending.rest_rad:.3f} rad",
            rest_angle_rad=ending.rest_rad,
            release_at_s=loop.t + ending.release_start_s,
            ends_at_s=loop.t + ending.duration_s,
        )

    # ----- the loop thread: the steps of a tick ----------------------------------------

    def _take_requests(self, loop: _Tick) -> None:
        """The e-stop signal, then the queued commands, at the start of the tick."""
        sup = self.supervisor
        if self._estop.raised and not sup.estop:
            # E-stop overrides any stop already under way (shorter profile).
            reason = self._estop.reason() or "e-stop"
            sup.trip(reason, loop.now, loop.last_tau, estop=True)
            self.outcome = Outcome.ESTOPPED
            self.reason = reason
            self._emit(EventKind.ESTOP, loop.tick, loop.t, reason)
        while True:
            try:
                command = self._commands.get_nowait()
            except queue.Empty:
                return
            self._apply(loop, command)

    def _apply(self, loop: _Tick, command: Command) -> None:
        kind = command.kind
        if kind is CommandKind.STOP:
            if loop.ending is None and not self.supervisor.tripped:
                self._emit(EventKind.STOP, loop.tick, loop.t, command.reason)
                self._begin_ending(loop, Outcome.STOPPED, command.reason)
        elif kind is CommandKind.FAULT:
            self._trip(loop, command.reason, Outcome.FAULTED, EventKind.SAFETY_TRIP)
        elif kind is CommandKind.SAFETY_LIMITS and isinstance(command.limits, SafetyLimits):
            self.supervisor.limits = command.limits
            self._emit(EventKind.LIMITS_CHANGED, loop.tick, loop.t, command.reason, safety=asdict(command.limits))
        elif kind is CommandKind.GAIN_LIMITS and isinstance(command.limits, GainLimits):
            self.controller.set_gain_limits(command.limits)
            self._emit(EventKind.LIMITS_CHANGED, loop.tick, loop.t, command.reason, gain_limits=asdict(command.limits))

    def _read(self, loop: _Tick) -> ActuatorReading:
        """This tick's reading (tick 0: the one the motor gave when it was enabled)."""
        if loop.tick == 0 and self._first_reading is not None:
            return self._first_reading
        try:
            return self.actuator.read()
        except ActuatorError as exc:
            self._trip(loop, f"actuator read failed: {exc}", Outcome.FAULTED, EventKind.SAFETY_TRIP)
            return ActuatorReading(math.nan, math.nan, math.nan, loop.now, fresh=False)

    def _target(self, loop: _Tick) -> tuple[float, float]:
        """The desired angle and the law's torque authority this tick."""
        if loop.ending is not None:
            into = loop.t - loop.ending_t0
            return loop.ending.position(into), loop.ending.authority(into)
        return self._desired_at(loop, loop.t), authority_fade_in(loop.t, self.config.authority_fade_s)

    def _desired_at(self, loop: _Tick, t: float) -> float:
        """The desired angle at session time ``t`` (this tick's or an earlier one)."""
        if loop.ending is not None and t >= loop.ending_t0:
            return loop.ending.position(t - loop.ending_t0)
        traj = self.trajectory
        assert traj is not None
        return traj.position(t)

    def _control(self, loop: _Tick, q_des: float, reading: ActuatorReading) -> tuple[ControllerOutput, bool]:
        """The law's output this tick, and whether it was held (stale reading).

        After stale readings the law is stepped once per missed period, on the angle
        interpolated between its last sample and this one: its differences stay over
        one period, as the laws are defined, and the gap's motion is spread over it
        instead of arriving as one step.
        """
        if not reading.fresh and loop.out is not None:
            return loop.out, True
        periods = loop.clock.periods_since_last()
        q = loop.clock.on_schedule_rad(reading)
        if not math.isfinite(q):
            q = q_des
        period = self.config.period_s
        law = self.controller
        for i in range(1, periods):
            q_i = loop.law_q + (q - loop.law_q) * i / periods
            law.step(self._desired_at(loop, loop.t - (periods - i) * period), q_i, period)
        out = law.step(q_des, q, period)
        loop.out = out
        loop.law_q = q
        return out, False

    def _wearer(self, loop: _Tick) -> float:
        """The simulated wearer's torque this tick (NaN without a simulated wearer)."""
        wearer = self.config.wearer
        if wearer is None:
            return math.nan
        loop.wstate, wout = wearer_step(wearer, loop.wstate, loop.t, self.config.period_s)
        self.actuator.set_wearer_torque(wout.torque_nm)
        return wout.torque_nm

    def _flags(self, loop: _Tick, out: ControllerOutput, fresh: bool, held: bool, authority: float) -> int:
        """The tick's flag bits; the first tick of a gain-limit episode is an event."""
        flags = SampleFlag.TORQUE_SATURATED if out.saturated else SampleFlag.NONE
        bits = out.limit_bits
        if bits and not held:
            flags |= bits
            new_bits = bits & ~loop.gain_limit_active
            if new_bits:
                held_gains = gain_limit_names(new_bits)
                reason = f"gain limit holds {', '.join(held_gains)}"
                self._emit(
                    EventKind.GAIN_LIMIT, loop.tick, loop.t, reason, gains=held_gains, kp=out.kp, ki=out.ki, kd=out.kd
                )
        if not held:
            loop.gain_limit_active = bits
        if not fresh:
            flags |= SampleFlag.STALE_FEEDBACK
        if held:
            flags |= SampleFlag.HELD_OUTPUT
        if self.pacer.last_missed:
            flags |= SampleFlag.LATE_TICK
        if loop.ending is not None:
            flags |= SampleFlag.WIND_DOWN
        elif self.trajectory is not None and self.trajectory.fading(loop.t):
            flags |= SampleFlag.FADE_IN
        if authority < 1.0:
            flags |= SampleFlag.TORQUE_RAMP
        return int(flags)

    def _supervise(
        self, loop: _Tick, reading: ActuatorReading, q_des: float, torque_nm: float, out: ControllerOutput
    ) -> tuple[float, bool]:
        """Checks, the exercise's end and the wind-down's; the torque to write and whether it is over."""
        sup = self.supervisor
        if not sup.tripped:
            gains = out.kp + out.ki + out.kd
            reason = sup.check(
                loop.now,
                reading.angle_rad,
                reading.velocity_rad_s,
                reading.fresh,
                reading.error_code,
                q_des,
                torque_nm,
                gains,
                self.pacer.last_missed,
                reading_time_s=reading.timestamp_s,
            )
            if reason is not None:
                self._trip(loop, reason, Outcome.FAULTED, EventKind.SAFETY_TRIP)
            elif loop.ending is None and loop.t >= self.config.trajectory.duration_s:
                self._begin_ending(loop, Outcome.COMPLETED, "exercise completed")
            elif loop.ending is not None and loop.t - loop.ending_t0 >= loop.ending.duration_s:
                return 0.0, True
        if not sup.tripped:
            return torque_nm, False
        self._state = LoopState.STOPPING
        return sup.safe_stop_torque(loop.now, reading.velocity_rad_s)

    def _write(self, loop: _Tick, torque_nm: float) -> float:
        try:
            return self.actuator.write(torque_nm)
        except ActuatorError as exc:
            self._trip(loop, f"actuator write failed: {exc}", Outcome.FAULTED, EventKind.SAFETY_TRIP)
            return 0.0

    def _publish(self, loop: _Tick, sample: Sample) -> None:
        try:
            self.samples.put_nowait(sample)
            loop.overflowing = False
        except queue.Full:
            self.dropped_samples += 1
            if not loop.overflowing:
                loop.overflowing = True
                self._emit(EventKind.QUEUE_OVERFLOW, loop.tick, loop.t, "sample queue full: samples dropped")
        self._snapshot = sample

    def _tick(self, loop: _Tick) -> bool:
        """One tick's steps; True when the session is over."""
        self._take_requests(loop)
        reading = self._read(loop)
        loop.t = loop.clock.observe(loop.tick, reading)
        q_des, authority = self._target(loop)
        out, held = self._control(loop, q_des, reading)
        tau_h = self._wearer(loop)
        flags = self._flags(loop, out, reading.fresh, held, authority)
        torque, done = self._supervise(loop, reading, q_des, authority * out.torque_nm, out)
        if self.supervisor.tripped:
            flags |= SampleFlag.SAFE_STOP
        sent = self._write(loop, torque)
        loop.last_tau = sent
        q, qd = reading.angle_rad, reading.velocity_rad_s
        sample: Sample = (loop.tick, loop.t, q_des, q, qd, sent, out.proxy_rad, out.kp, out.ki, out.kd, tau_h, flags)
        self._publish(loop, sample)
        return done

    def _run(self) -> None:
        if not self._begin():
            return
        opened_s = self._clock()
        period = self.config.period_s
        pacer = self.pacer
        loop = _Tick(period, wall_clock=self.actuator.samples_on_wall_clock)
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
            ticks=ticks,
        )
        self.finished.set()
        if self._on_finish is not None:
            self._on_finish(self.outcome, self.reason)
