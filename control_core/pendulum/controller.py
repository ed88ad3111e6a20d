"""The pendulum protocol as a controller: one pure step per loop tick.

:func:`pendulum_step` takes the measured angle and velocity, moves through the phases
of :mod:`control_core.pendulum.protocol` and returns the torque to write. The control
law of the controlled phases is a PD on the phase's target plus the static torque of
the current model at the target (``tau_g cos q_des + K (q_des - q_r)``), scaled by the
phase's authority (0 during the release, ramped back in at the return).

The derivative term acts on the measured velocity low-passed at
:data:`VELOCITY_CUTOFF_HZ`: the velocity of a noisy or coarse encoder differentiated at
1 kHz jumps by a whole count per tick (0.5 mrad of angle noise is 0.7 rad/s of velocity
noise, 2 N m through ``kd``), which would saturate the torque of a hold planned close
to the limit and so leave the hold's torque unknown.

The real-time loop calls it in place of a tracking controller; the offline simulator
(:mod:`control_core.pendulum.simulate`) calls the same function.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from control_core.pendulum.protocol import (
    PendulumPhase,
    PendulumProtocol,
    next_phase,
    phase_authority,
    phase_finished,
    phase_target,
)
from control_core.pendulum.settle import SettleState, settle_init, settle_step
from control_core.plant import PlantParams, static_torque_nm


class PendulumState(NamedTuple):
    """Where the protocol is.

    Attributes:
        phase: Current phase.
        trial: 0-based trial index.
        phase_start_s: Time the phase began.
        from_angle_rad: Measured angle when the phase began.
        rest_angle_rad: Measured angle before the first lift (the return target).
        settle: Settle test of the release (reset at each release).
        velocity_rad_s: The measured velocity, low-passed (:func:`filtered_velocity`).
    """

    phase: PendulumPhase
    trial: int
    phase_start_s: float
    from_angle_rad: float
    rest_angle_rad: float
    settle: SettleState
    velocity_rad_s: float = 0.0


VELOCITY_CUTOFF_HZ = 15.0
"""Cut-off of the first-order low-pass on the velocity of the derivative term."""


def filtered_velocity(previous_rad_s: float, measured_rad_s: float, dt_s: float) -> float:
    """One step of the low-pass at :data:`VELOCITY_CUTOFF_HZ` (restarted from a non-finite value)."""
    if not math.isfinite(previous_rad_s):
        return measured_rad_s
    alpha = 1.0 - math.exp(-2.0 * math.pi * VELOCITY_CUTOFF_HZ * dt_s)
    return previous_rad_s + alpha * (measured_rad_s - previous_rad_s)


class PendulumCommand(NamedTuple):
    """What the loop writes and records at one tick.

    Attributes:
        q_des_rad: Target angle (the measured angle during the release).
        qd_des_rad_s: Target velocity.
        torque_nm: Torque to write (0 during the release).
        authority: Share of the control torque applied, in [0, 1].
        phase: Phase of this tick (after any change at this tick).
        trial: 0-based trial index of this tick.
        phase_changed: True on the first tick of a phase.
        done: True once every trial has finished.
    """

    q_des_rad: float
    qd_des_rad_s: float
    torque_nm: float
    authority: float
    phase: PendulumPhase
    trial: int
    phase_changed: bool
    done: bool


def hold_torque_nm(
    protocol: PendulumProtocol,
    model: PlantParams,
    q_des_rad: float,
    qd_des_rad_s: float,
    angle_rad: float,
    velocity_rad_s: float,
) -> float:
    """The control law of the controlled phases at full authority.

    PD on the target plus the model's static torque at the target
    (``tau_g cos q_des + K (q_des - q_r)``).
    """
    pd = protocol.kp_nm_rad * (q_des_rad - angle_rad) + protocol.kd_nm_s_rad * (qd_des_rad_s - velocity_rad_s)
    return pd + static_torque_nm(model, q_des_rad)


def state_target(protocol: PendulumProtocol, state: PendulumState, t_s: float, angle_rad: float) -> tuple[float, float]:
    """Target angle and velocity of the phase ``state`` is in, at time ``t_s``."""
    t_in = t_s - state.phase_start_s
    return phase_target(protocol, state.phase, t_in, state.from_angle_rad, state.rest_angle_rad, angle_rad)


def pendulum_init(t_s: float, angle_rad: float) -> PendulumState:
    """Start of the protocol: the first lift begins now from the measured rest angle."""
    return PendulumState(PendulumPhase.LIFT, 0, t_s, angle_rad, angle_rad, settle_init(angle_rad))


def pendulum_step(
    protocol: PendulumProtocol,
    model: PlantParams,
    state: PendulumState,
    t_s: float,
    angle_rad: float,
    velocity_rad_s: float,
    dt_s: float,
) -> tuple[PendulumState, PendulumCommand]:
    """Advance the protocol by one tick and compute the torque.

    Args:
        protocol: The protocol.
        model: Current model of the leg (feed-forward of the controlled phases).
        state: State from :func:`pendulum_init` or the previous step.
        t_s: Time of this tick.
        angle_rad: Measured angle.
        velocity_rad_s: Measured velocity (low-passed here for the derivative term).
        dt_s: Loop period.

    Returns:
        The new state and this tick's command.
    """
    settle = state.settle
    velocity = filtered_velocity(state.velocity_rad_s, velocity_rad_s, dt_s)
    settled = False
    if state.phase is PendulumPhase.RELEASE:
        settle, settled = settle_step(protocol, settle, angle_rad, velocity_rad_s, dt_s)
    state = state._replace(settle=settle, velocity_rad_s=velocity)
    changed = False
    t_in = t_s - state.phase_start_s
    if phase_finished(protocol, state.phase, t_in, state.from_angle_rad, state.rest_angle_rad, settled):
        phase, trial = next_phase(state.phase, state.trial, protocol.trials)
        changed = phase is not state.phase or trial != state.trial
        if changed:
            state = PendulumState(phase, trial, t_s, angle_rad, state.rest_angle_rad, settle_init(angle_rad), velocity)
            t_in = 0.0
    q_des, qd_des = phase_target(protocol, state.phase, t_in, state.from_angle_rad, state.rest_angle_rad, angle_rad)
    authority = phase_authority(protocol, state.phase, t_in)
    torque = 0.0
    if authority > 0.0:
        torque = authority * hold_torque_nm(protocol, model, q_des, qd_des, angle_rad, velocity)
    done = state.phase is PendulumPhase.DONE
    return state, PendulumCommand(q_des, qd_des, torque, authority, state.phase, state.trial, changed, done)
