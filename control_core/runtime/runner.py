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
- commands (stop, fault, new limits) arrive through a ``SimpleQueue`` and an e-stop
  through a flag, all taken at the start of the next tick.

Every ending goes through the supervisor's safe stop (ramp to damping, damping, ramp to
zero, motor out of active mode); the session's status says why: ``completed`` (the
trajectory ended), ``stopped`` (operator stop), ``faulted`` (a safety trip or e-stop,
with its reason).
"""

from __future__ import annotations

import contextlib
import gc
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

from control_core.actuators.base import Actuator, ActuatorError, ActuatorReading
from control_core.controllers import Controller, ControllerParams, GainLimits
from control_core.runtime.telemetry import Event, EventKind, Sample, SampleFlag, SessionStatus, snapshot_dict
from control_core.runtime.timing import (
    DeadlinePacer,
    TimingStats,
    request_realtime_priority,
    set_switch_interval,
)
from control_core.safety import SafetyLimits, SafetySupervisor
from control_core.trajectories import BaseTrajectory, FadeIn, check_trajectory
from control_core.wearer import WearerParams, WearerState, wearer_step


class StartRefusedError(RuntimeError):
    """The session cannot start; the message says why."""


class SampleSink(Protocol):
    """Where the loop puts each tick's sample: never blocks, raises ``queue.Full`` when full."""

    def put_nowait(self, item: Sample, /) -> None: ...


class EventSink(Protocol):
    """Where the loop puts events (rare; must not block for long)."""

    def put(self, item: Event, /) -> None: ...


class SharedFlag(Protocol):
    """A flag another process can raise (``multiprocessing.Value``); non-zero means set."""

    value: int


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


_STATE_IDLE = "idle"
_STATE_RUNNING = "running"
_STATE_STOPPING = "stopping"
_STATE_FINISHED = "finished"


class SessionRunner:
    """Runs one session's control loop in a background thread.

    Args:
        actuator: The backend, not yet started; the runner owns it from now on.
        config: What to run.
        sample_queue: Where per-tick samples go (bounded; created when None). Any
            object with a non-blocking ``put_nowait`` that raises ``queue.Full`` will do.
        event_queue: Where events go (unbounded; created when None).
        estop_flag: A shared flag checked at every tick, so an e-stop from another
            process acts without any thread of this one having to run first.
        estop_reason: Reads the reason of an e-stop raised through ``estop_flag``.
        clock: Monotonic clock.
        on_finish: Called from the loop thread with the final status and reason.
        on_loop_end: Called from the loop thread after the last tick and the final zero
            torque, before the actuator is stopped (which may take a while: a bus
            shutdown, a trace flush).

    Concurrency: :meth:`stop`, :meth:`estop`, :meth:`fault`, :meth:`update_safety_limits`,
    :meth:`update_gain_limits`, :meth:`snapshot` and :meth:`timing` may be called from any
    thread; they take effect at the next tick.
    """

    def __init__(
        self,
        actuator: Actuator,
        config: RunConfig,
        *,
        sample_queue: SampleSink | None = None,
        event_queue: EventSink | None = None,
        estop_flag: SharedFlag | None = None,
        estop_reason: Callable[[], str] | None = None,
        clock: Callable[[], float] = time.monotonic,
        on_finish: Callable[[SessionStatus, str], None] | None = None,
        on_loop_end: Callable[[], None] | None = None,
    ) -> None:
        self.actuator = actuator
        self.config = config
        self.samples: SampleSink = sample_queue if sample_queue is not None else queue.Queue(maxsize=60000)
        self.events: EventSink = event_queue if event_queue is not None else queue.Queue()
        self._estop_flag = estop_flag
        self._estop_reason_source = estop_reason
        self._clock = clock
        self._on_finish = on_finish
        self._on_loop_end = on_loop_end
        self._commands: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self._estop_requested = False
        self._estop_reason = "e-stop"
        self.pacer = DeadlinePacer(config.period_s, clock=clock)
        self.supervisor = SafetySupervisor(config.safety)
        self._safety_limits = config.safety
        self.controller = Controller(config.controller)
        self._thread: threading.Thread | None = None
        self._state = _STATE_IDLE
        self._snapshot: Sample | None = None
        self.status = SessionStatus.RUNNING
        self.reason = ""
        self.dropped_samples = 0
        self.end_tick = -1
        self.finished = threading.Event()
        self.trajectory: FadeIn | None = None
        self.start_angle_rad = math.nan

    # ----- control from other threads -------------------------------------------------

    def start(self) -> ActuatorReading:
        """Open the actuator, check the start angle and launch the loop thread.

        Raises:
            StartRefusedError: The actuator could not start, or the measured angle is
                outside the range of motion, or the faded trajectory breaks a limit.
        """
        if self._state != _STATE_IDLE:
            raise StartRefusedError("this runner has already been started")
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
        self.start_angle_rad = reading.angle_rad
        self._state = _STATE_RUNNING
        self._thread = threading.Thread(target=self._run, name="control-loop", daemon=True)
        self._thread.start()
        return reading

    def stop(self, reason: str = "stopped by operator") -> None:
        """End the session through the safe stop, status ``stopped``."""
        self._commands.put(("stop", reason))

    def estop(self, reason: str = "e-stop") -> None:
        """Emergency stop: acts at the next tick, status ``faulted``."""
        self._estop_reason = reason
        self._estop_requested = True

    def fault(self, reason: str) -> None:
        """Trip the supervisor from outside (e.g. the recorder failed)."""
        self._commands.put(("fault", reason))

    def update_safety_limits(self, limits: SafetyLimits) -> None:
        """Replace the supervisor's limits at the next tick (recorded as an event)."""
        self._safety_limits = limits
        self._commands.put(("safety_limits", limits))

    def update_gain_limits(self, limits: GainLimits) -> None:
        """Replace the controller's gain limits at the next tick (recorded as an event)."""
        self._commands.put(("gain_limits", limits))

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
        snap = self._snapshot
        reason = self.reason or self.supervisor.reason
        return snapshot_dict(self._state, self.status.value, reason, snap, self.dropped_samples)

    # ----- the loop thread -----------------------------------------------------------

    def _emit(self, kind: EventKind, tick: int, t_s: float, reason: str = "", **data: Any) -> None:
        self.events.put(Event(kind=kind, tick=tick, t_s=t_s, reason=reason, data=data))

    def _handle_command(self, name: str, arg: Any, tick: int, t: float, now: float, last_tau: float) -> None:
        sup = self.supervisor
        if name == "stop":
            if sup.trip(str(arg), now, last_tau):
                self.status = SessionStatus.STOPPED
                self.reason = str(arg)
                self._emit(EventKind.STOP, tick, t, str(arg))
        elif name == "fault":
            if sup.trip(str(arg), now, last_tau):
                self.status = SessionStatus.FAULTED
                self.reason = str(arg)
                self._emit(EventKind.SAFETY_TRIP, tick, t, str(arg))
        elif name == "safety_limits":
            sup.limits = arg
            self._emit(EventKind.LIMITS_CHANGED, tick, t, "safety limits changed", safety=asdict(arg))
        elif name == "gain_limits":
            self.controller.set_gain_limits(arg)
            self._emit(EventKind.LIMITS_CHANGED, tick, t, "gain limits changed", gain_limits=asdict(arg))

    def _run(self) -> None:
        cfg = self.config
        period = cfg.period_s
        act = self.actuator
        sup = self.supervisor
        ctrl = self.controller
        traj = self.trajectory
        assert traj is not None
        samples = self.samples
        commands = self._commands
        pacer = self.pacer
        clock = self._clock
        wearer = cfg.wearer
        wstate = WearerState(0.0)
        duration = traj.duration_s
        set_switch_interval()
        # A full collection over a large heap (a server, a test runner) can hold the GIL
        # for tens of milliseconds. Objects alive at session start are moved out of the
        # collector's reach so its passes during the session stay short.
        gc.collect()
        gc.freeze()
        if cfg.realtime_priority:
            pacer.realtime_priority = request_realtime_priority()
        tick = 0
        last_tau = 0.0
        gain_limit_active = 0
        overflowing = False
        nan = math.nan
        self._emit(
            EventKind.START,
            0,
            0.0,
            "session started",
            start_angle_rad=self.start_angle_rad,
            realtime_priority=pacer.realtime_priority,
            period_s=period,
        )
        pacer.start()
        try:
            while True:
                pacer.wait()
                now = clock()
                t = tick * period
                # Commands and e-stop, taken at the start of the tick.
                if (
                    self._estop_requested or (self._estop_flag is not None and self._estop_flag.value)
                ) and not sup.estop:
                    # E-stop overrides any stop already under way (shorter profile).
                    estop_reason = self._estop_reason
                    if not self._estop_requested and self._estop_reason_source is not None:
                        estop_reason = self._estop_reason_source() or estop_reason
                    sup.trip(estop_reason, now, last_tau, estop=True)
                    self.status = SessionStatus.FAULTED
                    self.reason = estop_reason
                    self._emit(EventKind.ESTOP, tick, t, estop_reason)
                while True:
                    try:
                        name, arg = commands.get_nowait()
                    except queue.Empty:
                        break
                    self._handle_command(name, arg, tick, t, now, last_tau)
                # Read.
                try:
                    reading = act.read()
                    q, qd, fresh, err = reading.angle_rad, reading.velocity_rad_s, reading.fresh, reading.error_code
                except ActuatorError as exc:
                    q, qd, fresh, err = nan, nan, False, 0
                    if sup.trip(f"actuator read failed: {exc}", now, last_tau):
                        self.status = SessionStatus.FAULTED
                        self.reason = sup.reason
                        self._emit(EventKind.SAFETY_TRIP, tick, t, sup.reason)
                # Trajectory, wearer, controller.
                q_des = traj.position(t)
                flags = 0
                if wearer is not None:
                    wstate, wout = wearer_step(wearer, wstate, t, period)
                    tau_h = wout.torque_nm
                    act.set_wearer_torque(tau_h)
                else:
                    tau_h = nan
                out = ctrl.step(q_des, q if math.isfinite(q) else q_des, period)
                tau = out.torque_nm
                if out.saturated:
                    flags |= SampleFlag.TORQUE_SATURATED
                bits = out.limit_bits
                if bits:
                    flags |= bits
                    new_bits = bits & ~gain_limit_active
                    if new_bits:
                        held = [n for n, b in (("kp", 2), ("ki", 4), ("kd", 8)) if new_bits & b]
                        self._emit(
                            EventKind.GAIN_LIMIT,
                            tick,
                            t,
                            f"gain limit holds {', '.join(held)}",
                            gains=held,
                            kp=out.kp,
                            ki=out.ki,
                            kd=out.kd,
                        )
                gain_limit_active = bits
                if not fresh:
                    flags |= SampleFlag.STALE_FEEDBACK
                if pacer.last_missed:
                    flags |= SampleFlag.LATE_TICK
                if traj.fading(t):
                    flags |= SampleFlag.FADE_IN
                # Supervisor.
                if not sup.tripped:
                    reason = sup.check(
                        now, q, qd, fresh, err, q_des, tau, out.kp + out.ki + out.kd, pacer.last_missed
                    )
                    if reason is None and t >= duration:
                        if sup.trip("trajectory completed", now, last_tau):
                            self.status = SessionStatus.COMPLETED
                            self.reason = "trajectory completed"
                    elif reason is not None and sup.trip(reason, now, last_tau):
                        self.status = SessionStatus.FAULTED
                        self.reason = reason
                        self._emit(EventKind.SAFETY_TRIP, tick, t, reason)
                done = False
                if sup.tripped:
                    self._state = _STATE_STOPPING
                    tau, done = sup.safe_stop_torque(now, qd)
                    flags |= SampleFlag.SAFE_STOP
                # Write.
                try:
                    sent = act.write(tau)
                except ActuatorError as exc:
                    sent = 0.0
                    if sup.trip(f"actuator write failed: {exc}", now, last_tau):
                        self.status = SessionStatus.FAULTED
                        self.reason = sup.reason
                        self._emit(EventKind.SAFETY_TRIP, tick, t, sup.reason)
                last_tau = sent
                sample: Sample = (tick, t, q_des, q, qd, sent, out.proxy_rad, out.kp, out.ki, out.kd, tau_h, flags)
                try:
                    samples.put_nowait(sample)
                    overflowing = False
                except queue.Full:
                    self.dropped_samples += 1
                    if not overflowing:
                        overflowing = True
                        self._emit(EventKind.QUEUE_OVERFLOW, tick, t, "sample queue full: samples dropped")
                self._snapshot = sample
                tick += 1
                if done:
                    break
        except Exception as exc:  # the loop must always end with the motor off
            self.status = SessionStatus.FAULTED
            self.reason = f"control loop error: {type(exc).__name__}: {exc}"
            self._emit(EventKind.SAFETY_TRIP, tick, tick * period, self.reason)
        finally:
            # Timing of the loop itself, before the actuator's shutdown takes its time.
            pacer.finish()
            timing = pacer.stats().as_dict()
            # Whatever went wrong above, the motor is commanded to zero and leaves its
            # active mode; a failure here must not kill the thread before END is sent.
            with contextlib.suppress(Exception):
                act.write(0.0)
            if self._on_loop_end is not None:
                with contextlib.suppress(Exception):
                    self._on_loop_end()
            try:
                act.stop()
            except Exception as exc:
                self.reason = f"{self.reason}; actuator stop failed: {exc}"
            self.end_tick = tick - 1
            self._state = _STATE_FINISHED
            self._emit(
                EventKind.END,
                max(tick - 1, 0),
                max(tick - 1, 0) * period,
                self.reason,
                status=self.status.value,
                timing=timing,
                dropped_samples=self.dropped_samples,
                ticks=tick,
            )
            self.finished.set()
            if self._on_finish is not None:
                self._on_finish(self.status, self.reason)

