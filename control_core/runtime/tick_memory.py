"""What the control loop carries from one tick to the next."""

from __future__ import annotations

import math

from control_core.reflex import ReflexState
from control_core.runtime.sample_clock import SampleClock
from control_core.wearer import WearerState
from control_core.wind_down import WindDown


class TickMemory:
    """What the loop carries from one tick to the next (one thread uses it)."""

    __slots__ = (
        "clock",
        "commanded_at",
        "ending",
        "ending_authority0",
        "ending_t0",
        "gain_limit_active",
        "last_authority",
        "last_tau",
        "now",
        "overflowing",
        "recovering_until",
        "rstate",
        "t",
        "tick",
        "wstate",
    )

    def __init__(self, period_s: float, *, wall_clock: bool, reflex: ReflexState | None) -> None:
        self.clock = SampleClock(period_s, wall_clock=wall_clock)
        self.tick = 0
        self.t = 0.0
        self.now = 0.0
        self.commanded_at = math.nan
        self.recovering_until = -math.inf
        self.last_tau = 0.0
        self.last_authority = 0.0
        self.gain_limit_active = 0
        self.overflowing = False
        self.wstate = WearerState(0.0)
        self.rstate = reflex
        self.ending: WindDown | None = None
        self.ending_t0 = 0.0
        self.ending_authority0 = 1.0
