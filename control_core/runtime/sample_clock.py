"""The loop's samples put back on its schedule.

The laws are defined on samples one period apart (backward differences over a constant
T, the control notes' discrete forms). A simulated leg samples exactly so: its plant
advances one period per command. A real motor does not. It samples when the command it
answers arrives, and a command goes out when the loop thread gets to it: a fraction of
a millisecond after its deadline, a different fraction every tick, and after a stall
the loop skips the deadlines it missed (``LATE_TICK``). Fed to the law as they are,
samples taken 0.3 ms late then on time read as a burst of speed; stepped with their
true, uneven intervals, the PSMC proxy's second difference is no longer a second
derivative. Either way the loop's scheduling jitter reaches the torque, as tens of
newton metres from one tick to the next on a fast sine.

So for an actuator whose samples follow the wall clock
(``Actuator.samples_on_wall_clock``) the loop puts each sample back on the schedule:

- **Slots.** The schedule counts deadlines, skipped ones included. A fresh reading
  answers the command of the previous tick, so its sample belongs to that tick's slot
  (or a later one, before this tick's, when the loop stalled between that tick's
  deadline and its command), and the tick's session time is one period after it (tick
  0 uses the reading of the motor's enable, the slot before the first). After a
  skipped deadline the session time jumps with the schedule, as the leg did.
- **Lateness.** ``sample_time_s`` (when the command the reply answers was sent) minus
  its slot's time is the sample's offset; the least offset is that of a sample taken on
  time (a thread can run late, never early), and the sample's lateness is how much its
  offset exceeds that. The law is given the angle moved back by the lateness along the
  measured velocity (:meth:`SampleClock.on_schedule_rad`). The least offset is a leaky
  minimum (it rises by ``LEAK_PERIODS`` of a period per sample, 10 ns at 1 kHz: well
  above the drift between two clocks of one machine, well below what a late sample
  costs the law when the minimum is pulled back) so that a drift cannot build up;
  lateness is bounded to ``MAX_LATENESS_PERIODS``.
- **Gaps.** :meth:`SampleClock.periods_since_last` says how many slots passed since the
  last sample the law saw (more than one after stale readings or a skipped deadline);
  the loop fills them in.

For any other actuator the slot is the tick, the session time ``tick * period`` and the
lateness 0: nothing changes.
"""

from __future__ import annotations

import math

from control_core.actuators.base import ActuatorReading

MAX_SAMPLE_INTERVAL_PERIODS = 50
"""Longest gap the law is stepped over, in periods (longer gaps trip first)."""
MAX_LATENESS_PERIODS = 10.0
LEAK_PERIODS = 1e-5
"""How fast the on-time offset rises per sample, in periods (see the module docstring)."""


class SampleClock:
    """Slots, session times and lateness of one loop's samples (one thread uses it).

    Args:
        period_s: The loop's period.
        wall_clock: The actuator samples on the wall clock (see the module docstring).
    """

    def __init__(self, period_s: float, *, wall_clock: bool) -> None:
        self.period_s = period_s
        self.wall_clock = wall_clock
        self._schedule = -1
        self._base = -1
        """The slot of the latest tick (its deadline's index, skipped deadlines counted)."""
        self.slot = -1
        """The slot this tick's sample belongs to."""
        self._law_slot: int | None = None
        self._on_time_offset_s: float | None = None
        self.lateness_s = 0.0

    def begin_tick(self, tick: int, skipped_deadlines: int) -> float:
        """Start a tick (``skipped_deadlines`` so far, this tick's included).

        Returns:
            The tick's session time, until :meth:`observe` places its sample.
        """
        if not self.wall_clock:
            self.slot = tick
            return tick * self.period_s
        self._base = self._schedule
        self.slot = self._base
        self._schedule = tick + skipped_deadlines
        return (self.slot + 1) * self.period_s

    def observe(self, tick: int, reading: ActuatorReading) -> float:
        """Place this tick's reading on the schedule; the tick's session time.

        A sample later than a period belongs to a later slot, up to the one before this
        tick's own (the loop stalled between a deadline and its command); a stale reading
        keeps the last lateness.
        """
        s = reading.sample_time_s
        period = self.period_s
        if not self.wall_clock or not reading.fresh or s is None or tick == 0:
            return (self.slot + (1 if self.wall_clock else 0)) * period
        offset = s - self._base * period
        on_time = self._on_time_offset_s
        on_time = offset if on_time is None else on_time + LEAK_PERIODS * period
        late = offset - on_time
        extra = max(0, min(math.floor(late / period), self._schedule - 1 - self._base))
        self.slot = self._base + extra
        offset -= extra * period
        self._on_time_offset_s = min(on_time, offset)
        self.lateness_s = min(offset - self._on_time_offset_s, MAX_LATENESS_PERIODS * period)
        return (self.slot + 1) * period

    def on_schedule_rad(self, reading: ActuatorReading) -> float:
        """The reading's angle at its slot's instant (moved back by its lateness)."""
        v = reading.velocity_rad_s
        if self.lateness_s == 0.0 or not math.isfinite(v):
            return reading.angle_rad
        return reading.angle_rad - v * self.lateness_s

    def periods_since_last(self) -> int:
        """Slots since the last sample the law saw (bounded); marks this one as seen."""
        last = self._law_slot
        self._law_slot = self.slot
        periods = 1 if last is None else self.slot - last
        return min(max(periods, 1), MAX_SAMPLE_INTERVAL_PERIODS)
