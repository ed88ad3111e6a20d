"""Live loop-timing figures that do not stall the control loop.

``SessionRunner.timing()`` computes its percentiles with ``np.percentile`` over the
pacer's whole lateness window (65 536 values). That partition runs in C while holding
the GIL for about 1-3 ms on this machine, long enough for the 1 kHz loop thread to miss
one to three deadlines each time it is called. Measured: calling it once a second from
the server cost a few missed ticks per second.

So while a session runs, :func:`live_timing` reads the pacer's counters (plain
attributes) and computes p50/p99 over the most recent :data:`RECENT_TICKS` lateness
values only (a partition of 2 000 values takes tens of microseconds). The figures are
labelled accordingly (``lateness_window_ticks``). After the session ended, the full
statistics are used (nothing competes with the loop any more).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from control_core.runtime.runner import SessionRunner

RECENT_TICKS = 2000
"""Lateness values the live percentiles cover (2 s at 1 kHz)."""


def live_timing(runner: SessionRunner) -> dict[str, Any]:
    """Timing statistics of ``runner``; cheap (GIL-friendly) while its loop runs."""
    pacer = runner.pacer
    lateness = getattr(pacer, "_lateness", None)
    if runner.finished.is_set() or not isinstance(lateness, np.ndarray):
        out = runner.timing().as_dict()
        out["lateness_window_ticks"] = min(int(out["ticks"]), getattr(pacer, "_window", int(out["ticks"])))
        return out
    ticks = int(pacer.ticks)
    n = min(ticks, RECENT_TICKS, len(lateness))
    if n:
        recent = np.take(lateness, np.arange(ticks - n, ticks), mode="wrap")
        k50, k99 = int(0.5 * (n - 1)), int(0.99 * (n - 1))
        part = np.partition(recent, (k50, k99))
        p50, p99 = float(part[k50]), float(part[k99])
    else:
        p50 = p99 = 0.0
    start = getattr(pacer, "_start_s", None)
    clock = getattr(pacer, "_clock", None)
    elapsed = (clock() - start) if (start is not None and clock is not None) else 0.0
    return {
        "ticks": ticks,
        "missed_ticks": int(pacer.missed_ticks),
        "late_ticks": int(pacer.late_ticks),
        "worst_missed_streak": int(pacer.worst_missed_streak),
        "achieved_rate_hz": ticks / elapsed if elapsed > 0 else 0.0,
        "lateness_p50_us": p50 * 1e6,
        "lateness_p99_us": p99 * 1e6,
        "lateness_max_us": float(pacer.max_lateness_s) * 1e6,
        "period_s": float(pacer.period_s),
        "realtime_priority": bool(pacer.realtime_priority),
        "lateness_window_ticks": n,
    }
