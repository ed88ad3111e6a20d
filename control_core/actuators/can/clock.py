"""The bus's wall-clock timestamps on the monotonic clock.

python-can stamps frames with ``time.time()``; the loop measures on ``time.monotonic()``.
Converting one reading of each clock at the moment of use is fragile: a thread switch
between the two calls (a GIL hand-over takes a fraction of a millisecond) shifts the
pair by that much. :func:`wall_minus_monotonic_s` measures the offset once, from the
tightest of a few bracketed readings; the two clocks drift apart by parts per million,
far below a tick over a session.
"""

from __future__ import annotations

import time

_TRIES = 7


def wall_minus_monotonic_s() -> float:
    """``time.time() - time.monotonic()``, measured without a thread switch in between."""
    best_width = float("inf")
    best = 0.0
    for _ in range(_TRIES):
        before = time.monotonic()
        wall = time.time()
        after = time.monotonic()
        if after - before < best_width:
            best_width = after - before
            best = wall - 0.5 * (before + after)
    return best
