"""The pendulum test in the real-time loop: the protocol's phases, one step per tick.

:class:`PendulumExercise` runs :func:`control_core.pendulum.controller.pendulum_step`
(the same function the offline simulator uses) on the loop's measurements:

- **lift** the relaxed shank to the start angle (minimum-jerk, bounded speed; PD plus
  the current model's static torque), **hold**, **release** (torque exactly 0 until the
  swing settles or ``max_release_s`` passes), **return** to the rest angle with the
  authority ramped back in; then the next trial; after the last, the runner winds the
  leg down as after any exercise;
- every sample carries its phase in the contract's protocol-phase bits
  (:func:`~control_core.pendulum.marking.phase_flags`), and each phase change is an
  event ``protocol_phase`` with the 1-based trial number and the phase name, so the
  record keeps the trials apart;
- during the release the leg swings freely (:attr:`free_swing`): a stop then takes the
  supervisor's one safe stop (damping, then zero torque), never a controlled move that
  would catch the swinging leg;
- while a safe stop runs the protocol does not advance (``advance=False``): the phase
  bits keep saying where it stopped.

A stale reading holds the last command (the release's zero included), as the tracking
laws hold their output. The derivative term's low-passed velocity is the protocol's
(:func:`~control_core.pendulum.controller.filtered_velocity`), in the wind-down too.
"""

from __future__ import annotations

from typing import Any

from control_core.actuators.base import ActuatorReading
from control_core.contract import EventKind
from control_core.controllers import ControllerOutput, GainLimits
from control_core.pendulum.controller import (
    PendulumCommand,
    PendulumState,
    filtered_velocity,
    hold_torque_nm,
    pendulum_init,
    pendulum_step,
    state_target,
)
from control_core.pendulum.marking import phase_flags
from control_core.pendulum.protocol import PendulumPhase
from control_core.runtime.config import PendulumRun
from control_core.runtime.exercise import DesiredAt, ExerciseTick
from control_core.runtime.sample_clock import SampleClock
from control_core.safety import SafetyLimits


class PendulumExercise:
    """The pendulum-test protocol as the loop's exercise.

    Args:
        run: Protocol, model and torque limit.
        period_s: Loop period.
    """

    def __init__(self, run: PendulumRun, period_s: float) -> None:
        self.run = run
        self.protocol = run.protocol
        self._period_s = period_s
        self.state: PendulumState | None = None
        self._last: ExerciseTick | None = None
        self._announced = False

    def open(self, start_angle_rad: float, limits: SafetyLimits) -> None:
        p = self.protocol
        if not limits.rom_min_rad <= p.start_angle_rad <= limits.rom_max_rad:
            raise ValueError(
                f"the start angle {p.start_angle_rad:.3f} rad is outside the range of motion "
                f"[{limits.rom_min_rad:.3f}, {limits.rom_max_rad:.3f}] rad"
            )
        self.state = pendulum_init(0.0, start_angle_rad)

    def _state(self) -> PendulumState:
        assert self.state is not None, "open() first"
        return self.state

    def target_at(self, t_s: float) -> tuple[float, float]:
        state = self._state()
        last = self._last
        return state_target(self.protocol, state, t_s, last.q_des_rad if last else state.rest_angle_rad)

    def desired_at(self, t_s: float) -> float:
        return self.target_at(t_s)[0]

    @property
    def free_swing(self) -> bool:
        return self.state is not None and self.state.phase is PendulumPhase.RELEASE

    @property
    def phase(self) -> PendulumPhase | None:
        """The current phase (None before the start)."""
        return None if self.state is None else self.state.phase

    def step(
        self, clock: SampleClock, t_s: float, reading: ActuatorReading, desired_at: DesiredAt, *, advance: bool
    ) -> ExerciseTick:
        last = self._last
        if last is not None and (not reading.fresh or not advance):
            return last._replace(held=not reading.fresh, event=None, finished=False)
        clock.periods_since_last()
        q = clock.on_schedule_rad(reading)
        self.state, cmd = pendulum_step(
            self.protocol, self.run.model, self._state(), t_s, q, reading.velocity_rad_s, self._period_s
        )
        event = None
        if cmd.phase_changed or not self._announced:
            self._announced = True
            event = self._phase_event(cmd)
        tick = ExerciseTick(
            cmd.q_des_rad,
            cmd.qd_des_rad_s,
            cmd.authority,
            cmd.torque_nm,
            self._output(cmd.torque_nm, cmd.q_des_rad, cmd.authority),
            False,
            phase_flags(cmd.phase),
            cmd.done,
            event,
        )
        self._last = tick
        return tick

    def follow(
        self,
        clock: SampleClock,
        t_s: float,
        reading: ActuatorReading,
        target: tuple[float, float],
        authority: float,
        desired_at: DesiredAt,
    ) -> ExerciseTick:
        last = self._last
        if last is not None and not reading.fresh:
            return last._replace(held=True, event=None, finished=False)
        clock.periods_since_last()
        q = clock.on_schedule_rad(reading)
        state = self._state()
        velocity = filtered_velocity(state.velocity_rad_s, reading.velocity_rad_s, self._period_s)
        self.state = state._replace(velocity_rad_s=velocity)
        full = hold_torque_nm(self.protocol, self.run.model, target[0], target[1], q, velocity)
        torque = authority * full
        phase = state.phase
        out = self._output(torque, target[0], authority)
        tick = ExerciseTick(target[0], target[1], authority, torque, out, False, phase_flags(phase), False)
        self._last = tick
        return tick

    def set_gain_limits(self, limits: GainLimits) -> bool:
        return False

    def _output(self, torque_nm: float, q_des_rad: float, authority: float) -> ControllerOutput:
        """The law's output as the sample records it: the PD gains scaled by the authority."""
        p = self.protocol
        saturated = abs(torque_nm) > self.run.torque_limit_nm
        return ControllerOutput(
            torque_nm, q_des_rad, p.kp_nm_rad * authority, 0.0, p.kd_nm_s_rad * authority, 0, saturated
        )

    def _phase_event(self, cmd: PendulumCommand) -> tuple[str, str, dict[str, Any]]:
        name = cmd.phase.name.lower()
        trials = self.protocol.trials
        reason = "all trials done" if cmd.done else f"trial {cmd.trial + 1} of {trials}: {name}"
        return str(EventKind.PROTOCOL_PHASE), reason, {"trial": cmd.trial + 1, "phase": name, "trials": trials}
