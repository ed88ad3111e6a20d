"""The fixed-rate control loop: read -> trajectory -> controller -> supervisor -> write.

:class:`SessionRunner` owns one actuator for one session. :meth:`SessionRunner.start`
opens the actuator in the caller's thread (so a refusal, e.g. an angle outside the
range of motion, is raised to the caller), then runs the loop in a background thread
at a fixed period on absolute deadlines (:class:`~control_core.runtime.timing.DeadlinePacer`).
No signal handlers are installed: the runner works when started from any thread.

The loop never waits on anything outside it:

- samples go to a bounded queue with ``put_nowait``; a full queue is counted and
  reported as an event, never waited on;
- the latest state is published as one tuple reference (:meth:`snapshot` reads it);
- commands (:class:`~control_core.runtime.commands.Command`) arrive through a
  ``SimpleQueue`` and the e-stop through a signal read at every tick, all taken at the
  start of the next tick.

Every ending goes through the supervisor's safe stop (ramp to damping, damping, ramp to
zero, motor out of active mode); the outcome says why: ``completed`` (the trajectory
ended), ``stopped`` (operator stop), ``faulted`` (a safety trip or e-stop, with its
reason).
"""

from __future__ import annotations

import contextlib
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

from control_core.actuators.base import Actuator, ActuatorError, ActuatorReading
from control_core.contract import Event, EventKind, Outcome, Sample, SampleFlag, gain_limit_names
from control_core.controllers import Controller, ControllerOutput, ControllerParams, GainLimits
from control_core.runtime.commands import Command, CommandKind, EstopSignal, LocalEstop
from control_core.runtime.interface import CommandMethods, LoopState, StartRefusedError
from control_core.runtime.snapshot import snapshot_dict
from control_core.runtime.timing import (
    DeadlinePacer,
    TimingStats,
    freeze_heap,
    request_realtime_priority,
    set_switch_interval,
)
from control_core.safety import SafetyLimits, SafetySupervisor
from control_core.trajectories import BaseTrajectory, FadeIn, check_trajectory
from control_core.wearer import WearerParams, WearerState, wearer_step

__all__ = ["RunConfig", "SessionRunner", "StartRefusedError"]


class SampleSink(Protocol):
    """Where the loop puts each tick's sample: never blocks, raises ``queue.Full`` when full."""

    def put_nowait(self, item: Sample, /) -> None: ...


class EventSink(Protocol):
    """Where the loop puts events (rare; must not block for long)."""

    def put(self, item: Event, /) -> None: ...


@dataclass(frozen=True)
class RunConfig:
    """What a session runs.

    Attributes:
        controller: Control law and parameters.
        trajectory: Desired angle (the runner fades into it from the measured angle).
        safety: Supervisor limits.
        period_s: Loop period (1 kHz by default).
        fade_in_s: Duration of the blend from the start angle into the trajectory.
        wearer: Simulated wearer torque (simulated legs only; None: relaxed / real).
        realtime_priority: Ask the OS for SCHED_FIFO for the loop thread.
    """

    controller: ControllerParams
    trajectory: BaseTrajectory
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    period_s: float = 0.001
    fade_in_s: float = 1.0
    wearer: WearerParams | None = None
    realtime_priority: bool = True


class _Tick:
    """What the loop carries from one tick to the next (one thread uses it)."""

    __slots__ = ("gain_limit_active", "last_tau", "now", "overflowing", "t", "tick", "wstate")

    def __init__(self) -> None:
        self.tick = 0
        self.t = 0.0
        self.now = 0.0
        self.last_tau = 0.0
        self.gain_limit_active = 0
        self.overflowing = False
        self.wstate = WearerState(0.0)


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
        self.outcome: Outcome | None = None
        self.reason = ""
        self.dropped_samples = 0
        self.end_tick = -1
        self.finished = threading.Event()
        self.trajectory: FadeIn | None = None
        self.start_angle_rad = math.nan

    # ----- control from other threads -------------------------------------------------

    def start(self) -> float:
        """Open the actuator, check the start angle and launch the loop thread.

        Returns:
            The measured start angle.

        Raises:
            StartRefusedError: The actuator could not start, or the measured angle is
                outside the range of motion, or the faded trajectory breaks a limit.
        """
        if self._state != LoopState.IDLE:
            raise StartRefusedError("this runner has already been started")
        reading = self._open_actuator()
        self.start_angle_rad = reading.angle_rad
        self._state = LoopState.RUNNING
        self._thread = threading.Thread(target=self._run, name="control-loop", daemon=True)
        self._thread.start()
        return reading.angle_rad

    def _open_actuator(self) -> ActuatorReading:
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

    def submit(self, command: Command) -> None:
        """Queue a command for the next tick."""
        if isinstance(command.limits, SafetyLimits):
            self._safety_limits = command.limits
        self._commands.put(command)

    def estop(self, reason: str = "e-stop") -> None:
        """Emergency stop: acts at the next tick, outcome ``faulted``."""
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

    # ----- the loop thread: its steps ------------------------------------------------

    def _emit(self, kind: EventKind, tick: int, t_s: float, reason: str = "", **data: Any) -> None:
        self.events.put(Event(kind=kind, tick=tick, t_s=t_s, reason=reason, data=data))

    def _trip(self, loop: _Tick, reason: str, outcome: Outcome, kind: EventKind | None) -> None:
        """Start the safe stop for ``reason``; the first reason and outcome stay."""
        if self.supervisor.trip(reason, loop.now, loop.last_tau):
            self.outcome = outcome
            self.reason = reason
            if kind is not None:
                self._emit(kind, loop.tick, loop.t, reason)

    def _prepare(self) -> None:
        """Loop-thread set-up: switch interval, a quiet heap, real-time priority, START."""
        set_switch_interval()
        freeze_heap()
        if self.config.realtime_priority:
            self.pacer.realtime_priority = request_realtime_priority()
        self._emit(
            EventKind.START,
            0,
            0.0,
            "session started",
            start_angle_rad=self.start_angle_rad,
            realtime_priority=self.pacer.realtime_priority,
            period_s=self.config.period_s,
        )

    def _take_requests(self, loop: _Tick) -> None:
        """The e-stop signal, then the queued commands, at the start of the tick."""
        sup = self.supervisor
        if self._estop.raised and not sup.estop:
            # E-stop overrides any stop already under way (shorter profile).
            reason = self._estop.reason() or "e-stop"
            sup.trip(reason, loop.now, loop.last_tau, estop=True)
            self.outcome = Outcome.FAULTED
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
            self._trip(loop, command.reason, Outcome.STOPPED, EventKind.STOP)
        elif kind is CommandKind.FAULT:
            self._trip(loop, command.reason, Outcome.FAULTED, EventKind.SAFETY_TRIP)
        elif kind is CommandKind.SAFETY_LIMITS and isinstance(command.limits, SafetyLimits):
            self.supervisor.limits = command.limits
            self._emit(EventKind.LIMITS_CHANGED, loop.tick, loop.t, command.reason, safety=asdict(command.limits))
        elif kind is CommandKind.GAIN_LIMITS and isinstance(command.limits, GainLimits):
            self.controller.set_gain_limits(command.limits)
            self._emit(EventKind.LIMITS_CHANGED, loop.tick, loop.t, command.reason, gain_limits=asdict(command.limits))

    def _read(self, loop: _Tick) -> tuple[float, float, bool, int]:
        """Angle, velocity, freshness and error code of this tick's reading."""
        try:
            r = self.actuator.read()
        except ActuatorError as exc:
            self._trip(loop, f"actuator read failed: {exc}", Outcome.FAULTED, EventKind.SAFETY_TRIP)
            return math.nan, math.nan, False, 0
        return r.angle_rad, r.velocity_rad_s, r.fresh, r.error_code

    def _control(self, loop: _Tick, q_des: float, q: float) -> tuple[ControllerOutput, float]:
        """The wearer's torque (simulated legs) and the law's output for this tick."""
        period = self.config.period_s
        wearer = self.config.wearer
        tau_h = math.nan
        if wearer is not None:
            loop.wstate, wout = wearer_step(wearer, loop.wstate, loop.t, period)
            tau_h = wout.torque_nm
            self.actuator.set_wearer_torque(tau_h)
        out = self.controller.step(q_des, q if math.isfinite(q) else q_des, period)
        return out, tau_h

    def _flags(self, loop: _Tick, out: ControllerOutput, fresh: bool, fading: bool) -> int:
        """The tick's flag bits; the first tick of a gain-limit episode is an event."""
        flags = SampleFlag.TORQUE_SATURATED if out.saturated else 0
        bits = out.limit_bits
        if bits:
            flags |= bits
            new_bits = bits & ~loop.gain_limit_active
            if new_bits:
                held = gain_limit_names(new_bits)
                self._emit(
                    EventKind.GAIN_LIMIT,
                    loop.tick,
                    loop.t,
                    f"gain limit holds {', '.join(held)}",
                    gains=held,
                    kp=out.kp,
                    ki=out.ki,
                    kd=out.kd,
                )
        loop.gain_limit_active = bits
        if not fresh:
            flags |= SampleFlag.STALE_FEEDBACK
        if self.pacer.last_missed:
            flags |= SampleFlag.LATE_TICK
        if fading:
            flags |= SampleFlag.FADE_IN
        return int(flags)

    def _supervise(
        self, loop: _Tick, reading: tuple[float, float, bool, int], q_des: float, out: ControllerOutput
    ) -> tuple[float, bool]:
        """Checks (or the trajectory's end); the torque to write and whether the stop is done."""
        sup = self.supervisor
        q, qd, fresh, err = reading
        if not sup.tripped:
            gains = out.kp + out.ki + out.kd
            reason = sup.check(loop.now, q, qd, fresh, err, q_des, out.torque_nm, gains, self.pacer.last_missed)
            if reason is not None:
                self._trip(loop, reason, Outcome.FAULTED, EventKind.SAFETY_TRIP)
            elif loop.t >= self.config.trajectory.duration_s:
                self._trip(loop, "trajectory completed", Outcome.COMPLETED, None)
        if not sup.tripped:
            return out.torque_nm, False
        self._state = LoopState.STOPPING
        return sup.safe_stop_torque(loop.now, qd)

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

    def _run(self) -> None:
        traj = self.trajectory
        assert traj is not None
        period = self.config.period_s
        pacer = self.pacer
        clock = self._clock
        loop = _Tick()
        self._prepare()
        pacer.start()
        try:
            while True:
                pacer.wait()
                loop.now = clock()
                loop.t = loop.tick * period
                self._take_requests(loop)
                reading = self._read(loop)
                q_des = traj.position(loop.t)
                out, tau_h = self._control(loop, q_des, reading[0])
                flags = self._flags(loop, out, reading[2], traj.fading(loop.t))
                torque, done = self._supervise(loop, reading, q_des, out)
                if self.supervisor.tripped:
                    flags |= SampleFlag.SAFE_STOP
                sent = self._write(loop, torque)
                loop.last_tau = sent
                q, qd = reading[0], reading[1]
                sample: Sample = (
                    loop.tick,
                    loop.t,
                    q_des,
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
                loop.tick += 1
                if done:
                    break
        except Exception as exc:  # the loop must always end with the motor off
            self.outcome = Outcome.FAULTED
            self.reason = f"control loop error: {type(exc).__name__}: {exc}"
            self._emit(EventKind.SAFETY_TRIP, loop.tick, loop.tick * period, self.reason)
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
