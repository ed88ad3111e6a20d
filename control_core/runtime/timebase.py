"""The loop's time: the machine's monotonic clock, or a virtual one.

Everything in the loop that reads or waits on time takes a :class:`TimeBase`: the pacer
(its clock, its sleep and how long it spins before a deadline), the supervisor's
feedback age (through the loop's ``now``) and an actuator that samples on the wall
clock. :data:`REAL_TIME` is the machine's. :class:`VirtualTime` is a clock that moves
only when the loop sleeps to its next deadline or when something is made to take time
(:meth:`VirtualTime.stall`), so a session runs as fast as the computer allows and every
stall, late reply or gap happens at an exact tick, whatever else the machine does.

Virtual time serves the tests of the loop's logic (pacing, supervision, gap filling,
wind-down, the pendulum test's phases) and any simulation that wants a session's
result without waiting for it. Nothing changes in the loop between the two: only the
time base given to the runner and to its actuator.
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class TimeBase:
    """A clock and a way to wait on it.

    Attributes:
        now: Monotonic time in seconds.
        sleep: Wait this many seconds.
        spin_s: The last part of each wait for a deadline that the pacer spins instead of
            sleeping (a sleep wakes up late by the scheduler's granularity; a virtual
            sleep does not).
    """

    now: Callable[[], float]
    sleep: Callable[[float], None]
    spin_s: float = 0.0


REAL_TIME = TimeBase(now=time.monotonic, sleep=time.sleep, spin_s=0.0002)
"""The machine's monotonic clock."""


class VirtualTime:
    """A clock that moves only when it is slept on or made to.

    Args:
        start_s: The clock's reading at first.
        read_cost_s: How much each reading advances it (0: the work between two
            readings takes no time).

    Callbacks scheduled with :meth:`at` run on the thread that moves the clock past
    their time (the loop thread, when the loop sleeps), before the reading that passes
    it returns: an e-stop or a stop "at 2.5 s" is seen at the same tick in every run.

    Concurrency: one thread moves the clock (the loop's); :meth:`at` may be called from
    any thread.
    """

    def __init__(self, start_s: float = 1000.0, *, read_cost_s: float = 0.0) -> None:
        self._now_s = start_s
        self.start_s = start_s
        self.read_cost_s = read_cost_s
        self._due: list[tuple[float, int, Callable[[], None]]] = []
        self._order = itertools.count()
        self._lock = threading.Lock()
        self.stalled_s = 0.0
        """Total time added by :meth:`stall`."""

    def now(self) -> float:
        """The clock's reading (advanced by ``read_cost_s``)."""
        if self.read_cost_s:
            self._move_to(self._now_s + self.read_cost_s)
        return self._now_s

    def sleep(self, seconds: float) -> None:
        """Move the clock ``seconds`` ahead (at once)."""
        if seconds > 0.0:
            self._move_to(self._now_s + seconds)

    def stall(self, seconds: float) -> None:
        """Something took ``seconds`` (a preempted thread, a late reply): move the clock."""
        if seconds > 0.0:
            self.stalled_s += seconds
            self._move_to(self._now_s + seconds)

    def at(self, t_s: float, callback: Callable[[], None]) -> None:
        """Run ``callback`` when the clock reaches ``t_s`` (seconds since ``start_s``)."""
        with self._lock:
            heapq.heappush(self._due, (self.start_s + t_s, next(self._order), callback))

    @property
    def elapsed_s(self) -> float:
        """Seconds since ``start_s``."""
        return self._now_s - self.start_s

    def timebase(self) -> TimeBase:
        """This clock as a loop's time base (no spinning: a virtual sleep is exact)."""
        return TimeBase(now=self.now, sleep=self.sleep, spin_s=0.0)

    def _move_to(self, target_s: float) -> None:
        while True:
            with self._lock:
                # A callback due within a nanosecond of the target is due: deadlines are sums
                # of periods, which float arithmetic leaves a hair short of round times.
                if not self._due or self._due[0][0] > target_s + 1e-9:
                    self._now_s = max(self._now_s, target_s)
                    return
                due_s, _, callback = heapq.heappop(self._due)
                self._now_s = max(self._now_s, due_s)
            callback()
