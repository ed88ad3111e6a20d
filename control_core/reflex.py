"""A velocity-dependent stretch reflex of the knee extensors: a model of spasticity.

Spasticity is a velocity-dependent increase of the resistance to passive stretch
(Lance 1980). Model-based studies of the Wartenberg pendulum test represent it as a
feedback of the extensors' lengthening velocity above a threshold, after a reflex
delay (Jun et al. 2006: the velocity threshold as a severity index; De Groote et al.
2018, PLoS ONE 13(10): e0205763, for a muscle-level version). This module keeps the
joint-level form:

1. The quadriceps are stretched when the knee flexes, i.e. when ``q' < 0`` in this
   project's convention (q = 0 full extension, q = -pi/2 hanging): the stretch
   velocity is ``v_s = -q'``.
2. Reflex drive after the delay ``d``: ``u(t) = gain * max(0, v_s(t - d) - threshold)``,
   capped at ``max_torque_nm``.
3. Optional first-order activation: ``a' = (u - a) / activation_time_s`` (exact step);
   with ``activation_time_s = 0`` the torque follows ``u`` directly.
4. Torque ``tau_reflex = a >= 0``: it resists flexion, pushing towards extension (+),
   and is added to the wearer torque ``tau_h`` of eq. 1.

The delay is a line of ``round(delay_s / dt_s)`` past stretch velocities held in the
explicit :class:`ReflexState`, so the step function stays pure. Gains, thresholds and
delays of the presets are assumptions of plausible order (a short-latency spinal
reflex of 30-60 ms), not fitted to patients.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from control_core.validation import ParameterError, require_non_negative, require_positive


@dataclass(frozen=True, slots=True)
class ReflexParams:
    """Velocity-threshold stretch reflex of the knee extensors.

    Attributes:
        gain_nm_s_rad: Torque per rad/s of stretch velocity above the threshold
            (0 disables the reflex).
        threshold_rad_s: Stretch velocity (-q') below which the reflex stays silent.
        delay_s: Reflex loop delay.
        activation_time_s: Time constant of the first-order activation (0: none).
        max_torque_nm: Largest reflex torque (muscle strength).
    """

    gain_nm_s_rad: float = 0.0
    threshold_rad_s: float = 0.5
    delay_s: float = 0.04
    activation_time_s: float = 0.03
    max_torque_nm: float = 30.0

    def __post_init__(self) -> None:
        require_non_negative("gain_nm_s_rad", self.gain_nm_s_rad)
        require_non_negative("threshold_rad_s", self.threshold_rad_s)
        require_non_negative("delay_s", self.delay_s)
        if self.delay_s > 0.5:
            raise ParameterError("delay_s", f"must be at most 0.5 s (a reflex loop), got {self.delay_s!r}")
        require_non_negative("activation_time_s", self.activation_time_s)
        require_positive("max_torque_nm", self.max_torque_nm)

    @property
    def active(self) -> bool:
        """True when the reflex can produce torque."""
        return self.gain_nm_s_rad > 0.0

    def delay_ticks(self, dt_s: float) -> int:
        """Length of the delay line at sample period ``dt_s``."""
        require_positive("dt_s", dt_s)
        return round(self.delay_s / dt_s)


class ReflexState(NamedTuple):
    """Delay line of past stretch velocities (oldest first) and the activation (N m)."""

    delayed_rad_s: tuple[float, ...]
    activation_nm: float


def reflex_init(params: ReflexParams, dt_s: float) -> ReflexState:
    """State of a reflex at rest (no stretch in the delay line, no activation)."""
    return ReflexState((0.0,) * params.delay_ticks(dt_s), 0.0)


def reflex_drive_nm(params: ReflexParams, stretch_velocity_rad_s: float) -> float:
    """Reflex drive ``gain * max(0, v_s - threshold)``, capped at the maximum torque."""
    excess = stretch_velocity_rad_s - params.threshold_rad_s
    if excess <= 0.0:
        return 0.0
    return min(params.gain_nm_s_rad * excess, params.max_torque_nm)


def reflex_step(
    params: ReflexParams, state: ReflexState, angle_rad: float, velocity_rad_s: float, dt_s: float
) -> tuple[ReflexState, float]:
    """Advance the reflex by one sample and return its torque.

    Args:
        params: Reflex parameters.
        state: Delay line and activation (from :func:`reflex_init` with the same
            ``dt_s``).
        angle_rad: Knee angle (unused by this velocity-only reflex; kept so that an
            angle-dependent threshold can replace it without changing callers).
        velocity_rad_s: Knee velocity q' (the quadriceps stretch when it is negative).
        dt_s: Sample period.

    Returns:
        The new state and the reflex torque in N m (>= 0, towards extension).
    """
    del angle_rad
    stretch = -velocity_rad_s
    line = state.delayed_rad_s
    if line:
        delayed = line[0]
        line = (*line[1:], stretch)
    else:
        delayed = stretch
    drive = reflex_drive_nm(params, delayed)
    tau_act = params.activation_time_s
    decay = math.exp(-dt_s / tau_act) if tau_act > 0.0 else 0.0
    activation = drive + (state.activation_nm - drive) * decay
    return ReflexState(line, activation), activation


RELAXED_REFLEX = ReflexParams()
"""No reflex: a relaxed, unimpaired leg (gain 0)."""

SPASTIC_REFLEX = ReflexParams(
    gain_nm_s_rad=6.0,
    threshold_rad_s=0.6,
    delay_s=0.04,
    activation_time_s=0.03,
    max_torque_nm=30.0,
)
"""A clearly spastic knee extensor: 6 N m per rad/s above 0.6 rad/s (about 34 deg/s) of
stretch, 40 ms delay, 30 ms activation. It brakes the first flexion swing so hard that
the leg barely passes its rest angle: on subjects A and B the relaxation index R2 falls
to about 1.0 (1.4 and 1.3 relaxed), far below the unimpaired 1.6."""

REFLEX_PRESETS: dict[str, ReflexParams] = {"relaxed": RELAXED_REFLEX, "spastic": SPASTIC_REFLEX}


def reflex_preset(name: str) -> ReflexParams:
    """Return the reflex preset ``name`` ("relaxed" or "spastic")."""
    try:
        return REFLEX_PRESETS[name]
    except KeyError:
        raise ParameterError("reflex", f"unknown preset {name!r}; known: {', '.join(REFLEX_PRESETS)}") from None
