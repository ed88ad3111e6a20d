"""The adaptive-interaction rule shared by APID and APSMC (paper eqs. 22-23).

``K' = lambda e_a c`` for each gain, where e_a is the adapted subsystem's error and c
the output of its proportional, integral and derivative parts:

- APID: e_a = e, c = (e, integral of e, e');
- APSMC: e_a = a' = p - q, c = (a', a, a'').

Each gain is integrated once per step within its limits
(:func:`~control_core.controllers.gains.bounded_update`).
"""

from __future__ import annotations

from control_core.controllers.gains import KD_LIMIT_BIT, KI_LIMIT_BIT, KP_LIMIT_BIT, bounded_update
from control_core.controllers.types import ControllerParams


def adapt_gains(
    params: ControllerParams,
    kp: float,
    ki: float,
    kd: float,
    e_a: float,
    c_p: float,
    c_i: float,
    c_d: float,
    dt_s: float,
) -> tuple[float, float, float, int]:
    """One step of eq. 22 on the three gains.

    Returns:
        The new Kp, Ki, Kd and the limit bits of the gains a limit held this step.
    """
    lam = params.adaptation
    lim = params.gain_limits
    bits = 0
    kp, held = bounded_update(kp, lam.kp * e_a * c_p, dt_s, lim.kp_min, lim.kp_max, lim.kp_rate_max_per_s)
    if held:
        bits |= KP_LIMIT_BIT
    ki, held = bounded_update(ki, lam.ki * e_a * c_i, dt_s, lim.ki_min, lim.ki_max, lim.ki_rate_max_per_s)
    if held:
        bits |= KI_LIMIT_BIT
    kd, held = bounded_update(kd, lam.kd * e_a * c_d, dt_s, lim.kd_min, lim.kd_max, lim.kd_rate_max_per_s)
    if held:
        bits |= KD_LIMIT_BIT
    return kp, ki, kd, bits
