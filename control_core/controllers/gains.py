"""Gain limits and the bounded integration of an adaptive law.

The adaptive laws of the paper (eq. 23 for APSMC, the same rule on the PID error for
APID) only ever increase Kp (its derivative is ``lambda * x * x >= 0``). With a large
adaptation rate the gains run away. Limits are therefore part of the law: every gain has
a [min, max] interval and a largest rate of change, applied at each step, and every step
in which a limit held a gain is reported.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from control_core.contract import SampleFlag
from control_core.validation import ParameterError, require_non_negative, require_positive

KP_LIMIT_BIT = int(SampleFlag.KP_LIMIT)
KI_LIMIT_BIT = int(SampleFlag.KI_LIMIT)
KD_LIMIT_BIT = int(SampleFlag.KD_LIMIT)
"""Bits of the limit mask in a controller's output: the sample row's flag bits."""


class Gains(NamedTuple):
    """The three PID gains (virtual coupling gains for PSMC/APSMC)."""

    kp: float
    ki: float
    kd: float


@dataclass(frozen=True, slots=True)
class GainLimits:
    """Bounds the adaptive laws may not cross.

    Attributes:
        kp_min, kp_max: Interval of Kp (N m/rad).
        ki_min, ki_max: Interval of Ki (N m/(rad s)).
        kd_min, kd_max: Interval of Kd (N m s/rad).
        kp_rate_max_per_s, ki_rate_max_per_s, kd_rate_max_per_s: Largest |dK/dt|.
    """

    kp_min: float = 50.0
    kp_max: float = 1000.0
    ki_min: float = 0.0
    ki_max: float = 100.0
    kd_min: float = 1.0
    kd_max: float = 30.0
    kp_rate_max_per_s: float = 200.0
    ki_rate_max_per_s: float = 50.0
    kd_rate_max_per_s: float = 10.0

    def __post_init__(self) -> None:
        for gain in ("kp", "ki", "kd"):
            lo = getattr(self, f"{gain}_min")
            hi = getattr(self, f"{gain}_max")
            require_non_negative(f"{gain}_min", lo)
            require_non_negative(f"{gain}_max", hi)
            if lo > hi:
                raise ParameterError(f"{gain}_min", f"must not exceed {gain}_max ({lo} > {hi})")
            require_positive(f"{gain}_rate_max_per_s", getattr(self, f"{gain}_rate_max_per_s"))

    def check_gains(self, gains: Gains, field_prefix: str = "") -> None:
        """Refuse initial gains outside the limits."""
        for name, value in zip(("kp", "ki", "kd"), gains, strict=True):
            lo = getattr(self, f"{name}_min")
            hi = getattr(self, f"{name}_max")
            if not lo <= value <= hi:
                raise ParameterError(
                    f"{field_prefix}{name}", f"initial value {value} is outside the gain limits [{lo}, {hi}]"
                )


UNLIMITED = GainLimits(
    kp_min=0.0,
    kp_max=1e12,
    ki_min=0.0,
    ki_max=1e12,
    kd_min=0.0,
    kd_max=1e12,
    kp_rate_max_per_s=1e15,
    ki_rate_max_per_s=1e15,
    kd_rate_max_per_s=1e15,
)
"""No effective limits (analysis only; never for a session with a wearer)."""


def bounded_update(
    value: float, rate_per_s: float, dt_s: float, lo: float, hi: float, rate_max_per_s: float
) -> tuple[float, bool]:
    """Integrate ``dK/dt = rate_per_s`` over ``dt_s`` within a rate limit and [lo, hi].

    Returns:
        The new value and whether a limit (rate, min or max) changed the result.
    """
    step = rate_per_s * dt_s
    held = False
    max_step = rate_max_per_s * dt_s
    if step > max_step:
        step = max_step
        held = True
    elif step < -max_step:
        step = -max_step
        held = True
    new = value + step
    if new > hi:
        new = hi
        held = True
    elif new < lo:
        new = lo
        held = True
    return new, held
