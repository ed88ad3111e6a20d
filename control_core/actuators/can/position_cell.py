"""The joint angle inside the reply's quantisation cell.

An AK motor's reply carries the output angle in 16 bits over its position range: 0.38
mrad per step on the ±12.5 rad tables. At 1 kHz one step between two samples is a speed
of 0.38 rad/s, so a law that differences the angle (all four here do, as the control
notes define them) sees the leg's motion as a train of one-step jumps. On a fast sine
that is ripple of several newton metres from tick to tick: the PSMC proxy turns a single
step into a 10 N m swing.

The reply also carries the motor's own velocity (12 bits, 0.024 rad/s per step on the
AK80-9), measured on its encoder before the gear. :func:`refine_angle` uses it to place
the angle inside the cell the reply names: the previous estimate moved on by the mean
of the two velocities over the sample interval, then clamped into the cell. The result
stays inside the cell (it cannot drift, and a wrong velocity costs at most what
quantisation already costs), and it follows the motion between steps instead of jumping
by them.

The firmware truncates when it encodes (as :func:`~control_core.actuators.can.codec.float_to_uint`
does), so the cell of a decoded value ``p`` is ``[p, p + step)``: the decoded value is
its lower edge. The same holds for the velocity, whose half-step bias (0.012 rad/s)
would otherwise walk the estimate to one edge of the cell and make it jump from there;
the velocities are taken at their cells' middles. On a sine with the reply's exact
quantisation the estimate's error changes by at most 0.06 mrad from one sample to the
next, against 0.38 mrad for the raw angle.
"""

from __future__ import annotations

import math

MAX_REFINE_INTERVAL_S = 0.05
"""Longest sample interval over which the estimate is carried; longer gaps restart it."""


def refine_angle(
    previous_rad: float,
    previous_velocity_rad_s: float,
    measured_rad: float,
    velocity_rad_s: float,
    interval_s: float,
    step_rad: float,
    velocity_step_rad_s: float,
) -> float:
    """The angle inside the reply's cell, from the previous estimate and the velocities.

    Args:
        previous_rad: The previous estimate (NaN: none, the measured value is returned).
        previous_velocity_rad_s: The velocity reported with the previous sample.
        measured_rad: The angle the reply decodes to (the cell's lower edge).
        velocity_rad_s: The velocity the reply reports.
        interval_s: Time between the two samples.
        step_rad: One quantisation step of the position field.
        velocity_step_rad_s: One step of the velocity field (the velocities are moved to
            their cells' middles).

    Returns:
        An angle in ``[measured_rad, measured_rad + step_rad]``; without a usable previous
        estimate the cell's middle.
    """
    middle = measured_rad + 0.5 * step_rad
    if not (math.isfinite(previous_rad) and 0.0 < interval_s <= MAX_REFINE_INTERVAL_S):
        return middle
    mean_velocity = 0.5 * (previous_velocity_rad_s + velocity_rad_s + velocity_step_rad_s)
    predicted = previous_rad + mean_velocity * interval_s
    if not math.isfinite(predicted):
        return middle
    return min(max(predicted, measured_rad), measured_rad + step_rad)
