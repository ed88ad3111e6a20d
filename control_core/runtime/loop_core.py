"""What one tick of the control loop does, without threads: read -> exercise -> supervisor -> write.

:class:`LoopCore` holds what the steps share (actuator, supervisor, exercise, pacer,
queues, outcome) and does one tick at a time (:meth:`LoopCore._tick`);
:class:`~control_core.runtime.runner.SessionRunner` adds the loop thread, the start and
the shutdown. The steps of a tick:

1. the e-stop signal, then queued commands (stop, fault, limit changes);
2. the actuator's reading, placed on the loop's schedule
   (:class:`~control_core.runtime.sample_clock.SampleClock`);
3. the exercise's step (:mod:`control_core.runtime.exercise`), or the wind-down's once
   the exercise is over;
4. the simulated wearer's torque (EMG-driven, plus the stretch reflex on the measured
   velocity), on simulated legs only;
5. flag bits; the supervisor's checks (a stall since the last tick among them: ridden
   through and recorded when the leg allows it), the exercise's end, the wind-down's
   end; the safe stop's torque once tripped;
6. the write (clamped by the actuator) and the sample.

Used by the loop thread only.
"""

from __future__ import annotations

import math
import queue
from dataclasses import asdict
from typing import Any

from control_core.actuators.base import Actuator, ActuatorError, ActuatorReading
from control_core.contract import Event, EventKind, Outcome, Sample, SampleFlag, gain_limit_names
from control_core.controllers import GainLimits
from control_core.reflex import reflex_step
from control_core.runtime.commands import Command, CommandKind, EstopSignal, LocalEstop
from control_core.runtime.config import RunConfig
from control_core.runtime.exercise import Exercise, ExerciseTick, TrackingExercise
from control_core.runtime.interface import LoopState
from control_core.runtime.pendulum_exercise import PendulumExercise
from control_core.runtime.sinks import SAMPLE_QUEUE_SIZE, EventSink, SampleSink
from control_core.runtime.snapshot import ENDING_EVENTS
from control_core.runtime.tick_memory import TickMemory
from control_core.runtime.timebase import TimeBase
from control_core.runtime.timing import DeadlinePacer, machine_load
from control_core.safety import (
    MAX_STALL_EVENTS,
    STALL_EVENT_S,
    STALL_RECOVERY_MAX_S,
    SafetyLimits,
    SafetySupervisor,
)
from control_core.trajectories import min_jerk_shape
from control_core.validation import ParameterError
from control_core.wearer import wearer_step
from control_core.wind_down import WindDownParams, plan_wind_down


def make_exercise(config: RunConfig) -> Exercise:
    """The exercise of ``config``: the pendulum test, or a tracked trajectory."""
    if config.pendulum is not None:
        return PendulumExercise(config.pendulum, config.period_s)
    return TrackingExercise(config)


class LoopCore:
    """The state the steps of a tick share, and the steps (see the module docstring).

    Args:
        actuator: The backend; the loop owns it.
        config: What to run.
        sample_queue: Where per-tick samples go (bounded; created when None).
        event_queue: Where events go (unbounded; created when None).
        estop: The e-stop signal read at every tick; a local one when None.
        timebase: The loop's clock and how it waits (the machine's, or virtual time).
    """

    def __init__(
        self,
        actuator: Actuator,
        config: RunConfig,
        *,
        sample_queue: SampleSink | None,
        event_queue: EventSink | None,
        estop: EstopSignal | None,
        timebase: TimeBase,
    ) -> None:
        self.actuator = actuator
        self.config = config
        self.samples: Any = sample_queue if sample_queue is not None else queue.Queue(maxsize=SAMPLE_QUEUE_SIZE)
        self.events: Any = event_queue if event_queue is not None else queue.Queue()
        self._estop: EstopSignal = estop if estop is not None else LocalEstop()
        self.timebase = timebase
        self._clock = timebase.now
        self._commands: queue.SimpleQueue[Command] = queue.SimpleQueue()
        self.pacer = DeadlinePacer(config.period_s, clock=timebase.now, sleep=timebase.sleep, spin_s=timebase.spin_s)
        self.supervisor = SafetySupervisor(
            config.safety,
            fault_name=actuator.fault_name,
            leg_moves_in_stall=actuator.samples_on_wall_clock,
            machine_load=machine_load,
        )
        self.exercise = make_exercise(config)
        self._state = LoopState.IDLE
        self._snapshot: Sample | None = None
        self._loop: TickMemory | None = None
        self._first_reading: ActuatorReading | None = None
        self.outcome: Outcome | None = None
        self.reason = ""
        self.dropped_samples = 0
        self.stalls_ridden = 0
        self.worst_stall_s = 0.0
        self.start_angle_rad = math.nan
        self.exercise_end_t_s: float | None = None

    def _emit(self, kind: str, tick: int, t_s: float, reason: str = "", **data: Any) -> None:
        if kind in ENDING_EVENTS and self.exercise_end_t_s is None:
            self.exercise_end_t_s = t_s
        self.events.put(Event(kind=kind, tick=tick, t_s=t_s, reason=reason, data=data))

    def _trip(self, loop: TickMemory, reason: str, outcome: Outcome, kind: EventKind | None) -> None:
        """Start the safe stop for ``reason``; the first reason and outcome stay."""
        if self.supervisor.trip(reason, loop.now, loop.last_tau):
            self.outcome = outcome
            self.reason = reason
            if kind is not None:
                self._emit(kind, loop.tick, loop.t, reason)

    def _begin_ending(self, loop: TickMemory, outcome: Outcome, reason: str) -> None:
        """The exercise is over: plan the wind-down from the target's angle and speed now."""
        limits = self.supervisor.limits
        rom = (limits.rom_min_rad, limits.rom_max_rad)
        params = self.config.wind_down or WindDownParams()
        q0, v0 = self.exercise.target_at(loop.t)
        try:
            ending = plan_wind_down(params, q0, v0, rom, self.start_angle_rad)
        except ParameterError as exc:
            self._trip(loop, f"cannot wind down: {exc}", Outcome.FAULTED, EventKind.SAFETY_TRIP)
            return
        loop.ending, loop.ending_t0, loop.ending_authority0 = ending, loop.t, loop.last_authority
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

    def _take_requests(self, loop: TickMemory) -> None:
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

    def _apply(self, loop: TickMemory, command: Command) -> None:
        kind = command.kind
        if kind is CommandKind.STOP:
            if loop.ending is None and not self.supervisor.tripped:
                self._emit(EventKind.STOP, loop.tick, loop.t, command.reason)
                if self.exercise.free_swing:
                    # The leg swings without control: catching it with a move would jolt it.
                    self._trip(loop, f"{command.reason} (during a free swing: safe stop)", Outcome.STOPPED, None)
                else:
                    self._begin_ending(loop, Outcome.STOPPED, command.reason)
        elif kind is CommandKind.FAULT:
            self._trip(loop, command.reason, Outcome.FAULTED, EventKind.SAFETY_TRIP)
        elif kind is CommandKind.SAFETY_LIMITS and isinstance(command.limits, SafetyLimits):
            self.supervisor.limits = command.limits
            self._emit(EventKind.LIMITS_CHANGED, loop.tick, loop.t, command.reason, safety=asdict(command.limits))
        elif (
            kind is CommandKind.GAIN_LIMITS
            and isinstance(command.limits, GainLimits)
            and self.exercise.set_gain_limits(command.limits)
        ):
            limits = asdict(command.limits)
            self._emit(EventKind.LIMITS_CHANGED, loop.tick, loop.t, command.reason, gain_limits=limits)

    def _read(self, loop: TickMemory) -> ActuatorReading:
        """This tick's reading (tick 0: the one the motor gave when it was enabled)."""
        if loop.tick == 0 and self._first_reading is not None:
            return self._first_reading
        try:
            return self.actuator.read()
        except ActuatorError as exc:
            self._trip(loop, f"actuator read failed: {exc}", Outcome.FAULTED, EventKind.SAFETY_TRIP)
            return ActuatorReading(math.nan, math.nan, math.nan, loop.now, fresh=False)

    def _desired_at(self, t: float) -> float:
        """The desired angle at session time ``t`` (this tick's or an earlier one)."""
        loop = self._loop
        if loop is not None and loop.ending is not None and t >= loop.ending_t0:
            return loop.ending.position(t - loop.ending_t0)
        return self.exercise.desired_at(t)

    def _exercise_tick(self, loop: TickMemory, reading: ActuatorReading) -> ExerciseTick:
        """The exercise's step, or the wind-down's once the exercise is over."""
        ending = loop.ending
        if ending is None:
            advance = not self.supervisor.tripped
            return self.exercise.step(loop.clock, loop.t, reading, self._desired_at, advance=advance)
        into = loop.t - loop.ending_t0
        authority = ending.authority(into)
        a0 = loop.ending_authority0
        fade_s = self.config.authority_fade_s
        if a0 < 1.0:
            back = min_jerk_shape(into / fade_s)[0] if fade_s > 0.0 and into < fade_s else 1.0
            authority = min(authority, a0 + (1.0 - a0) * back)
        target = (ending.position(into), ending.velocity(into))
        return self.exercise.follow(loop.clock, loop.t, reading, target, authority, self._desired_at)

    def _wearer(self, loop: TickMemory, reading: ActuatorReading) -> float:
        """The simulated wearer's torque this tick (NaN without a simulated wearer).

        The EMG-driven torque, plus the stretch reflex driven by the measured velocity.
        """
        wearer, reflex = self.config.wearer, self.config.reflex
        if wearer is None and reflex is None:
            return math.nan
        torque = 0.0
        if wearer is not None:
            loop.wstate, wout = wearer_step(wearer, loop.wstate, loop.t, self.config.period_s)
            torque += wout.torque_nm
        if reflex is not None and loop.rstate is not None:
            v = reading.velocity_rad_s if math.isfinite(reading.velocity_rad_s) else 0.0
            loop.rstate, tau_r = reflex_step(reflex, loop.rstate, reading.angle_rad, v, self.config.period_s)
            torque += tau_r
        self.actuator.set_wearer_torque(torque)
        return torque

    def _flags(self, loop: TickMemory, x: ExerciseTick, fresh: bool) -> int:
        """The tick's flag bits; the first tick of a gain-limit episode is an event."""
        out, held = x.out, x.held
        flags = (SampleFlag.TORQUE_SATURATED if out.saturated else SampleFlag.NONE) | x.flags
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
        if x.authority < 1.0:
            flags |= SampleFlag.TORQUE_RAMP
        return int(flags)

    def _supervise(self, loop: TickMemory, reading: ActuatorReading, x: ExerciseTick) -> tuple[float, bool]:
        """Checks, the exercise's end and the wind-down's; the torque to write and whether it is over."""
        sup = self.supervisor
        torque_nm = x.torque_nm
        if not sup.tripped:
            out = x.out
            stall_s = self._stall_s(loop)
            budget_s = sup.stall_budget_s
            reason = sup.check(
                loop.now,
                reading.angle_rad,
                reading.velocity_rad_s,
                reading.fresh,
                reading.error_code,
                x.q_des_rad,
                torque_nm,
                out.kp + out.ki + out.kd,
                stall_s,
                reading_time_s=reading.timestamp_s,
            )
            if stall_s > 0.0 and reason is None:
                self._ridden(loop, stall_s, budget_s)
            if reason is not None:
                self._trip(loop, reason, Outcome.FAULTED, EventKind.SAFETY_TRIP)
            elif loop.ending is None and x.finished:
                self._begin_ending(loop, Outcome.COMPLETED, "exercise completed")
            elif loop.ending is not None and loop.t - loop.ending_t0 >= loop.ending.duration_s:
                return 0.0, True
        if not sup.tripped:
            return self._recover(loop, torque_nm), False
        self._state = LoopState.STOPPING
        return sup.safe_stop_torque(loop.now, reading.velocity_rad_s)

    def _stall_s(self, loop: TickMemory) -> float:
        """How much longer than a period the motor has held its last command, now (0 within two periods).

        Measured when the next command is decided, so a stall anywhere since the last
        write counts: between two ticks, or inside this one before its checks.
        """
        held_s = self._clock() - loop.commanded_at
        period = self.config.period_s
        return held_s - period if held_s > 2.0 * period else 0.0

    def _recover(self, loop: TickMemory, torque_nm: float) -> float:
        """After a ridden stall: the torque moved from the last written toward ``torque_nm`` at a bounded rate.

        Ends when it reaches the law's torque, or ``STALL_RECOVERY_MAX_S`` after the stall.
        """
        if loop.now >= loop.recovering_until:
            return torque_nm
        step = self.supervisor.limits.stall_recovery_nm_s * self.config.period_s
        last = loop.last_tau
        if abs(torque_nm - last) <= step:
            loop.recovering_until = -math.inf
            return torque_nm
        return last + step if torque_nm > last else last - step

    def _ridden(self, loop: TickMemory, stall_s: float, budget_s: float) -> None:
        """Count a stall ridden through; an event for a long one (up to ``MAX_STALL_EVENTS``)."""
        loop.recovering_until = loop.now + STALL_RECOVERY_MAX_S
        self.stalls_ridden += 1
        self.worst_stall_s = max(self.worst_stall_s, stall_s)
        if stall_s >= STALL_EVENT_S and self.stalls_ridden <= MAX_STALL_EVENTS:
            self._emit(
                EventKind.STALL,
                loop.tick,
                loop.t,
                f"the loop stalled {1000 * stall_s:.1f} ms (the leg allowed {1000 * budget_s:.1f} ms): ridden through",
                stall_ms=round(1000 * stall_s, 2),
                budget_ms=round(1000 * budget_s, 2),
            )

    def _write(self, loop: TickMemory, torque_nm: float) -> float:
        try:
            return self.actuator.write(torque_nm)
        except ActuatorError as exc:
            self._trip(loop, f"actuator write failed: {exc}", Outcome.FAULTED, EventKind.SAFETY_TRIP)
            return 0.0

    def _publish(self, loop: TickMemory, sample: Sample) -> None:
        try:
            self.samples.put_nowait(sample)
            loop.overflowing = False
        except queue.Full:
            self.dropped_samples += 1
            if not loop.overflowing:
                loop.overflowing = True
                self._emit(EventKind.QUEUE_OVERFLOW, loop.tick, loop.t, "sample queue full: samples dropped")
        self._snapshot = sample

    def _tick(self, loop: TickMemory) -> bool:
        """One tick's steps; True when the session is over."""
        self._take_requests(loop)
        reading = self._read(loop)
        loop.t = loop.clock.observe(loop.tick, reading)
        x = self._exercise_tick(loop, reading)
        if x.event is not None:
            self._emit(x.event[0], loop.tick, loop.t, x.event[1], **x.event[2])
        tau_h = self._wearer(loop, reading)
        flags = self._flags(loop, x, reading.fresh)
        torque, done = self._supervise(loop, reading, x)
        if self.supervisor.tripped:
            flags |= SampleFlag.SAFE_STOP
        elif torque != x.torque_nm and not done:
            flags |= SampleFlag.TORQUE_RAMP  # brought back to the law's torque after a stall
        sent = self._write(loop, torque)
        loop.last_tau, loop.last_authority = sent, x.authority
        loop.commanded_at = self._clock()
        q, qd, out = reading.angle_rad, reading.velocity_rad_s, x.out
        sample: Sample = (
            loop.tick,
            loop.t,
            x.q_des_rad,
            q,
            qd,
            sent,
            out.proxy_rad,
            out.kp,
            out.ki,
            out.kd,
            tau_h,
            flags,
        )
        self._publish(loop, sample)
        return done
