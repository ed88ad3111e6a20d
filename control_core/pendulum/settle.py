"""Settle test of the free swing: has the leg come to rest?

The leg counts as quiet while the magnitude of the low-passed velocity (first order,
time constant ``settle_filter_s``) is below ``settle_speed_rad_s`` and the angle stays
within ``settle_angle_rad`` of the angle where the quiet spell began. It is settled once
it has been quiet for ``settle_time_s``. The velocity is filtered before its magnitude
is taken, so the encoder's velocity quantum (one count per tick, 0.048 rad/s at 2^17
counts and 1 kHz) and measurement noise average out instead of adding up.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from control_core.pendulum.protocol import PendulumProtocol


class SettleState(NamedTuple):
    """Memory of the settle test.

    Attributes:
        reference_angle_rad: Angle at the start of the current quiet spell.
        quiet_s: Duration of the current quiet spell.
        velocity_rad_s: Low-passed q'.
    """

    reference_angle_rad: float
    quiet_s: float
    velocity_rad_s: float


def settle_init(angle_rad: float) -> SettleState:
    """Settle state at the release: no quiet spell yet, the held leg's velocity (0).

    The leg is at rest when released, so the test alone could call it settled within
    the first milliseconds if it did not move; :func:`~control_core.pendulum.protocol.
    phase_finished` therefore also waits for ``min_release_s``.
    """
    return SettleState(angle_rad, 0.0, 0.0)


def settle_step(
    protocol: PendulumProtocol, state: SettleState, angle_rad: float, velocity_rad_s: float, dt_s: float
) -> tuple[SettleState, bool]:
    """Update the settle test with one measurement; returns the state and ``settled``."""
    alpha = 1.0 - math.exp(-dt_s / protocol.settle_filter_s)
    filtered = state.velocity_rad_s + alpha * (velocity_rad_s - state.velocity_rad_s)
    quiet = (
        abs(filtered) < protocol.settle_speed_rad_s
        and abs(angle_rad - state.reference_angle_rad) < protocol.settle_angle_rad
    )
    if quiet:
        quiet_s = state.quiet_s + dt_s
        reference = state.reference_angle_rad
    else:
        quiet_s = 0.0
        reference = angle_rad
    return SettleState(reference, quiet_s, filtered), quiet_s >= protocol.settle_time_s
