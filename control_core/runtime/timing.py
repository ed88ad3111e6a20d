"""Fixed-deadline pacing on a monotonic clock, with jitter statistics.

Deadlines are absolute: tick k is due at ``start + k * period``. The pacer sleeps until
shortly before the deadline, then spins to it. A tick that starts late is counted and
its lateness recorded; deadlines that passed entirely are skipped and counted as
missed, never "caught up" in a burst.

The clock, the sleep and the spin margin are injectable so tests can drive the pacer
with a fake clock.
"""

from __future__ import annotations

import gc
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

DEFAULT_SWITCH_INTERVAL_S = 0.0005
"""Interpreter switch interval set for the control loop (default CPython: 5 ms)."""


def set_switch_interval(interval_s: float = DEFAULT_SWITCH_INTERVAL_S) -> float:
    """Bound how long another Python thread can hold the GIL; returns the old value."""
    old = sys.getswitchinterval()
    if interval_s < old:
        sys.setswitchinterval(interval_s)
    return old


def freeze_heap() -> float:
    """Collect once, then move every live object out of the cyclic collector's reach.

    A full collection over a large heap (a server, a test runner) holds the interpreter
    lock for tens of milliseconds: measured 40-110 ms in the server process, as many
    missed ticks for a loop thread there. The loop allocates a sample tuple per tick, so
    collections run on its thread too. Objects alive when a session starts are frozen
    (``gc.freeze``) so the collections during the session only walk what was allocated
    since. A previous freeze is undone first, so garbage from before is reclaimed.

    Returns:
        The seconds it took.
    """
    started = time.perf_counter()
    gc.unfreeze()
    gc.collect()
    gc.freeze()
    return time.perf_counter() - started


def machine_load() -> tuple[float, int] | None:
    """The machine's 1-minute load average and its number of cores (None where not known)."""
    try:
        return os.getloadavg()[0], os.cpu_count() or 1
    except OSError:
        return None


@dataclass(frozen=True, slots=True)
class TimingStats:
    """Summary of a loop's timing.

    Attributes:
        ticks: Ticks executed.
        missed_ticks: Deadlines skipped because a tick ran past them.
        late_ticks: Ticks that started later than ``late_threshold_s``.
        worst_missed_streak: Largest number of consecutive deadlines missed at once.
        achieved_rate_hz: Ticks per second of wall time since start.
        lateness_p50_us, lateness_p99_us, lateness_max_us: Start lateness.
        period_s: Nominal period.
        realtime_priority: Whether SCHED_FIFO was granted to the loop thread.
    """

    ticks: int
    missed_ticks: int
    late_ticks: int
    worst_missed_streak: int
    achieved_rate_hz: float
    lateness_p50_us: float
    lateness_p99_us: float
    lateness_max_us: float
    period_s: float
    realtime_priority: bool

    def as_dict(self) -> dict[str, float | int | bool]:
        """Plain-JSON form."""
        return {name: getattr(self, name) for name in self.__slots__}


class DeadlinePacer:
    """Waits for each tick's absolute deadline and keeps timing statistics.

    Args:
        period_s: Tick period.
        late_threshold_s: A tick starting later than this counts as late (default:
            half a period).
        spin_s: Final part of each wait spent spinning instead of sleeping.
        histogram_bin_s: Width of the lateness histogram's bins (percentiles are exact
            to one bin).
        histogram_range_s: Lateness covered by the histogram; later ticks fall in its
            last bin (the maximum is kept exactly).
        clock: Monotonic clock in seconds.
        sleep: Sleep function.

    Concurrency: stepped by one thread; :meth:`stats` may be called from any thread
    (it reads a consistent-enough copy; figures may lag by a tick).
    """

    def __init__(
        self,
        period_s: float,
        *,
        late_threshold_s: float | None = None,
        spin_s: float = 0.0002,
        histogram_bin_s: float = 1e-6,
        histogram_range_s: float = 0.02,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s: must be positive, got {period_s!r}")
        self.period_s = period_s
        self.late_threshold_s = period_s / 2 if late_threshold_s is None else late_threshold_s
        self.spin_s = spin_s
        self._clock = clock
        self._sleep = sleep
        # Lateness is kept as a histogram over the whole run: O(1) per tick, and a
        # percentile query is a cumulative sum over the bins (tens of microseconds),
        # where sorting a long window of values holds the GIL for milliseconds.
        self._bin_s = histogram_bin_s
        self._inv_bin = 1.0 / histogram_bin_s
        self._nbins = round(histogram_range_s / histogram_bin_s) + 1
        self._hist = np.zeros(self._nbins, dtype=np.int64)
        self._last_bin = self._nbins - 1
        self._start_s: float | None = None
        self._end_s: float | None = None
        self._next_s = 0.0
        self.ticks = 0
        self.missed_ticks = 0
        self.late_ticks = 0
        self.worst_missed_streak = 0
        self.last_missed = 0
        self.max_lateness_s = 0.0
        self.realtime_priority = False

    def start(self) -> None:
        """Set tick 0's deadline to now."""
        now = self._clock()
        self._start_s = now
        self._next_s = now
        self._end_s = None

    def finish(self) -> None:
        """Mark the end of the run: the achieved rate no longer counts time after it."""
        self._end_s = self._clock()

    def wait(self) -> float:
        """Block until the next deadline; return this tick's lateness in seconds.

        After a late tick, deadlines already passed are skipped (``last_missed``).
        """
        if self._start_s is None:
            self.start()
        deadline = self._next_s
        clock = self._clock
        now = clock()
        remaining = deadline - now - self.spin_s
        if remaining > 0:
            self._sleep(remaining)
        now = clock()
        while now < deadline:
            now = clock()
        lateness = now - deadline
        missed = int(lateness // self.period_s)
        self.last_missed = missed
        if missed:
            self.missed_ticks += missed
            if missed > self.worst_missed_streak:
                self.worst_missed_streak = missed
        self._next_s = deadline + (missed + 1) * self.period_s
        if lateness > self.late_threshold_s:
            self.late_ticks += 1
        if lateness > self.max_lateness_s:
            self.max_lateness_s = lateness
        b = int(lateness * self._inv_bin)
        self._hist[b if b < self._last_bin else self._last_bin] += 1
        self.ticks += 1
        return lateness

    def _percentiles(self, *qs: float) -> list[float]:
        """Upper edge of the bin holding each q-quantile, capped at the exact maximum."""
        cumulative = np.cumsum(self._hist)
        total = int(cumulative[-1])
        if total == 0:
            return [0.0 for _ in qs]
        out = []
        for q in qs:
            rank = max(1, math.ceil(q * total))
            index = int(np.searchsorted(cumulative, rank))
            out.append(min((index + 1) * self._bin_s, self.max_lateness_s))
        return out

    def stats(self) -> TimingStats:
        """Timing figures so far (cheap enough to call from another thread while the loop runs)."""
        p50, p99 = self._percentiles(0.50, 0.99)
        end = self._end_s if self._end_s is not None else self._clock()
        elapsed = (end - self._start_s) if self._start_s is not None else 0.0
        rate = self.ticks / elapsed if elapsed > 0 else 0.0
        return TimingStats(
            ticks=self.ticks,
            missed_ticks=self.missed_ticks,
            late_ticks=self.late_ticks,
            worst_missed_streak=self.worst_missed_streak,
            achieved_rate_hz=rate,
            lateness_p50_us=float(p50) * 1e6,
            lateness_p99_us=float(p99) * 1e6,
            lateness_max_us=self.max_lateness_s * 1e6,
            period_s=self.period_s,
            realtime_priority=self.realtime_priority,
        )
