"""How sure an identified value is: the 95 % interval and the widths a model can be trusted with.

Pure arithmetic on the fit's values and standard errors (no fitting library): the server
shows intervals and flags with it without loading scipy or the compiled simulator.
"""

from __future__ import annotations

import math

Z_95 = 1.96
"""Standard errors in a 95 % interval's half-width (value ± Z_95 · standard error)."""

CONFIDENT_HALF_WIDTH: dict[str, tuple[float, str]] = {
    "J": (0.05, "relative"),
    "tau_g": (0.05, "relative"),
    "A": (0.20, "relative"),
    "B": (0.05, "relative"),
    "K": (0.05, "relative"),
    "q_r": (0.02, "rad"),
}
"""Widest 95 % interval (half-width) of a value a model can be trusted with: 5 % of the
value (A: 20 %), 0.02 rad for q_r. A wider one is flagged."""


def uncertainty_flags(params: dict[str, float], std_errors: dict[str, float | None]) -> list[str]:
    """A sentence for each value this recording does not pin down (see :data:`CONFIDENT_HALF_WIDTH`).

    A value held fixed (standard error None) is not flagged.
    """
    flags = []
    for name, (limit, kind) in CONFIDENT_HALF_WIDTH.items():
        se = std_errors.get(name)
        if se is None or name not in params:
            continue
        half = Z_95 * se
        if not math.isfinite(half):
            flags.append(f"{name} is not determined by this recording")
        elif kind == "rad" and half > limit:
            flags.append(f"{name} uncertain: ± {half:.3f} rad (95 %), more than {limit:g} rad")
        elif kind == "relative" and half > limit * abs(params[name]):
            share = half / abs(params[name]) if params[name] else math.inf
            flags.append(f"{name} uncertain: ± {100 * share:.0f} % (95 %), more than {100 * limit:.0f} %")
    return flags
