"""What the loop runs between reading and supervising: the session's exercise.

The runner (:mod:`control_core.runtime.runner`) reads the actuator, asks the exercise
for this tick's target and torque, lets the supervisor check them and writes the
torque. Two exercises share that interface:

- :class:`TrackingExercise`: a trajectory faded in from the measured angle, tracked by
  one of the four control laws (this module);
- :class:`~control_core.runtime.pendulum_exercise.PendulumExercise`: the pendulum
  test's phases.

Each tick is either a step of the exercise (:meth:`Exercise.step`) or, once it is over
(completed or stopped), a step that follows the runner's wind-down target
(:meth:`Exercise.follow`) with the exercise's own law. What both return is an
:class:`ExerciseTick`.

One thread (the loop's) uses an exercise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

from control_core.actuators.base import ActuatorReading
from control_core.contract import SampleFlag
from control_core.controllers import Controller, ControllerOutput, GainLimits
from control_core.runtime.config import RunConfig
from control_core.runtime.sample_clock import SampleClock
from control_core.safety import SafetyLimits
from control_core.trajectories import FadeIn, check_trajectory
from control_core.wind_down import authority_fade_in

DesiredAt = Callable[[float], float]
"""The desired angle at an earlier session time (the wind-down's, once it began)."""


class ExerciseTick(NamedTuple):
    """One tick of an exercise.

    Attributes:
        q_des_rad: Target angle (recorded as ``q_des_rad``).
        qd_des_rad_s: Target velocity.
        authority: Share of the law's torque applied, in [0, 1].
        torque_nm: Torque to write, authority applied (before the supervisor).
        out: The law's output (proxy and gains are recorded from it).
        held: The reading was stale: the law was not stepped, its output held.
        flags: The exercise's own flag bits (``FADE_IN``, the protocol phase).
        finished: The exercise is over: the runner winds the leg down.
        event: An event to record this tick: ``(kind, reason, data)``.
    """

    q_des_rad: float
    qd_des_rad_s: float
    authority: float
    torque_nm: float
    out: ControllerOutput
    held: bool
    flags: int
    finished: bool
    event: tuple[str, str, dict[str, Any]] | None = None


class Exercise(Protocol):
    """What the runner needs of an exercise."""

    def open(self, start_angle_rad: float, limits: SafetyLimits) -> None:
        """Prepare for a start at the measured ``start_angle_rad``; ValueError refuses it."""
        ...

    def target_at(self, t_s: float) -> tuple[float, float]:
        """Target angle and velocity at ``t_s`` (where a wind-down starts from)."""
        ...

    def desired_at(self, t_s: float) -> float:
        """Target angle at ``t_s``."""
        ...

    @property
    def free_swing(self) -> bool:
        """True while the leg swings without control: a stop then takes the safe stop."""
        ...

    def step(
        self, clock: SampleClock, t_s: float, reading: ActuatorReading, desired_at: DesiredAt, *, advance: bool
    ) -> ExerciseTick:
        """This tick of the exercise (``advance`` False: a safe stop runs, phases stay)."""
        ...

    def follow(
        self,
        clock: SampleClock,
        t_s: float,
        reading: ActuatorReading,
        target: tuple[float, float],
        authority: float,
        desired_at: DesiredAt,
    ) -> ExerciseTick:
        """This tick of the wind-down: the exercise's law on the runner's ``target``."""
        ...

    def set_gain_limits(self, limits: GainLimits) -> bool:
        """Replace the law's gain limits; False when the exercise has none."""
        ...


class TrackingExercise:
    """A trajectory, faded in from the measured start angle, tracked by a control law.

    **Sample time.** A stale reading (no new sample) does not step the law: its last
    output is held (``held``). The next fresh sample steps it once per period missed,
    on angles interpolated from the last sample, so a reply gap neither kicks the
    torque nor winds up the integral (see :mod:`control_core.runtime.sample_clock`).
    """

    def __init__(self, config: RunConfig) -> None:
        assert config.controller is not None and config.trajectory is not None
        self.controller = Controller(config.controller)
        self._inner = config.trajectory
        self._fade_in_s = config.fade_in_s
        self._authority_fade_s = config.authority_fade_s
        self._period_s = config.period_s
        self.trajectory: FadeIn | None = None
        self._out: ControllerOutput | None = None
        self._law_q = math.nan

    def open(self, start_angle_rad: float, limits: SafetyLimits) -> None:
        traj = FadeIn(self._inner, start_angle_rad, self._fade_in_s)
        check_trajectory(traj, limits.rom_min_rad, limits.rom_max_rad, limits.velocity_limit_rad_s)
        self.trajectory = traj

    def _traj(self) -> FadeIn:
        assert self.trajectory is not None, "open() first"
        return self.trajectory

    def target_at(self, t_s: float) -> tuple[float, float]:
        traj = self._traj()
        return traj.position(t_s), traj.velocity(t_s)

    def desired_at(self, t_s: float) -> float:
        return self._traj().position(t_s)

    @property
    def free_swing(self) -> bool:
        return False

    def step(
        self, clock: SampleClock, t_s: float, reading: ActuatorReading, desired_at: DesiredAt, *, advance: bool
    ) -> ExerciseTick:
        traj = self._traj()
        q_des = traj.position(t_s)
        authority = authority_fade_in(t_s, self._authority_fade_s)
        out, held = self._control(clock, t_s, q_des, reading, desired_at)
        flags = int(SampleFlag.FADE_IN) if traj.fading(t_s) else 0
        finished = t_s >= self._inner.duration_s
        return ExerciseTick(q_des, traj.velocity(t_s), authority, authority * out.torque_nm, out, held, flags, finished)

    def follow(
        self,
        clock: SampleClock,
        t_s: float,
        reading: ActuatorReading,
        target: tuple[float, float],
        authority: float,
        desired_at: DesiredAt,
    ) -> ExerciseTick:
        out, held = self._control(clock, t_s, target[0], reading, desired_at)
        return ExerciseTick(target[0], target[1], authority, authority * out.torque_nm, out, held, 0, False)

    def set_gain_limits(self, limits: GainLimits) -> bool:
        self.controller.set_gain_limits(limits)
        return True

    def _control(
        self, clock: SampleClock, t_s: float, q_des: float, reading: ActuatorReading, desired_at: DesiredAt
    ) -> tuple[ControllerOutput, bool]:
        """The law's output this tick, and whether it was held (stale reading).

        After stale readings the law is stepped once per missed period, on the angle
        interpolated between its last sample and this one: its differences stay over
        one period, as the laws are defined, and the gap's motion is spread over it
        instead of arriving as one step.
        """
        if not reading.fresh and self._out is not None:
            return self._out, True
        periods = clock.periods_since_last()
        q = clock.on_schedule_rad(reading)
        if not math.isfinite(q):
            q = q_des
        period = self._period_s
        law = self.controller
        for i in range(1, periods):
            q_i = self._law_q + (q - self._law_q) * i / periods
            law.step(desired_at(t_s - (periods - i) * period), q_i, period)
        out = law.step(q_des, q, period)
        self._out = out
        self._law_q = q
        return out, False
