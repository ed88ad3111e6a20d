"""Matching MIT replies to the command frames they answer, for the ``can`` driver.

An MIT reply carries no sequence number; :class:`ReplyMatcher` pairs replies with the
frames the driver numbered as it sent them, by the rules set out in
:mod:`control_core.actuators.can.driver`. Pure bookkeeping: no bus, no clock of its own.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

from control_core.actuators.can.codec import MotorReply

MAX_OWED = 4096
"""Most unanswered frames remembered; older ones are written off."""


@dataclass(slots=True)
class PendingFrame:
    """A frame sent and not yet answered."""

    seq: int
    sent_wall_s: float
    sent_mono_s: float
    closed: bool = False  # answered, or its window ended


class ReplyArrival(NamedTuple):
    """A frame on the reply id: a decoded reply, or None when malformed."""

    reply: MotorReply | None
    generated_wall_s: float
    received_mono_s: float


class ReplyMatcher:
    """Matches replies to sent frames (the rules are in the ``can.driver`` module docstring)."""

    def __init__(self, *, late_horizon_s: float, tolerance_s: float) -> None:
        self._late_horizon_s = late_horizon_s
        self._tolerance_s = tolerance_s
        self._owed: deque[PendingFrame] = deque()
        self._held: list[ReplyArrival] = []
        self.awaited: PendingFrame | None = None
        self.fresh: tuple[PendingFrame, ReplyArrival] | None = None
        self.replies_ok = 0
        self.replies_late = 0
        self.replies_missing = 0

    @property
    def awaiting(self) -> bool:
        """True while the newest frame's window is open and unanswered."""
        return self.awaited is not None and not self.awaited.closed

    @property
    def holding(self) -> bool:
        """True while an ambiguous reply waits for more evidence."""
        return bool(self._held)

    def sent(self, seq: int, wall_s: float, mono_s: float) -> None:
        """A frame went out; it supersedes the previous one (whose window ends now)."""
        if self.awaited is not None:
            self._lose(self.awaited)
        pending = PendingFrame(seq, wall_s, mono_s)
        self._owed.append(pending)
        self.awaited = pending
        while len(self._owed) > MAX_OWED:
            self._lose(self._owed.popleft())

    def expire(self, now_mono_s: float) -> None:
        """Write off frames older than the late horizon."""
        limit = now_mono_s - self._late_horizon_s
        while self._owed and self._owed[0] is not self.awaited and self._owed[0].sent_mono_s < limit:
            self._lose(self._owed.popleft())

    def arrived(self, arrival: ReplyArrival) -> None:
        """A frame on the reply id came in; match it now if the evidence allows."""
        self._held.append(arrival)
        self._resolve(final=False)

    def finish_window(self) -> None:
        """The window ended: settle held replies, close what is still unanswered."""
        self._resolve(final=True)
        for pending in self._owed:
            if not pending.closed:
                pending.closed = True
                self.replies_missing += 1

    def _candidates(self, arrival: ReplyArrival) -> int:
        limit = arrival.generated_wall_s + self._tolerance_s
        count = 0
        for pending in self._owed:
            if pending.sent_wall_s > limit:
                break
            count += 1
        return count

    def _resolve(self, *, final: bool) -> None:
        while self._held:
            arrival = self._held[0]
            count = self._candidates(arrival)
            if count == 0:
                self._held.pop(0)
                self._unmatched(arrival)
                continue
            awaited_in = self.awaiting and count == len(self._owed)
            if not awaited_in or count == 1:
                self._held.pop(0)
                self._answer(self._owed.popleft(), arrival)
                continue
            if len(self._held) >= len(self._owed):
                self._assign_from_newest()  # first in, first out (extras match nothing)
            elif final and len(self._held) == 1:
                self._assign_from_newest()  # one reply: the older ones were lost
            elif final:
                self._assign_in_order()  # a burst cut short: the older ones come first
            return

    def _assign_in_order(self) -> None:
        held, self._held = self._held, []
        for arrival in held:
            self._answer(self._owed.popleft(), arrival)

    def _assign_from_newest(self) -> None:
        owed = list(self._owed)
        index = len(owed) - 1
        pairs: list[tuple[PendingFrame, ReplyArrival]] = []
        for arrival in reversed(self._held):
            limit = arrival.generated_wall_s + self._tolerance_s
            while index >= 0 and owed[index].sent_wall_s > limit:
                index -= 1
            if index < 0:
                self._unmatched(arrival)
                continue
            pairs.append((owed[index], arrival))
            index -= 1
        self._held.clear()
        for target, arrival in reversed(pairs):
            while self._owed[0] is not target:
                self._lose(self._owed.popleft())
            self._owed.popleft()
            self._answer(target, arrival)

    def _answer(self, pending: PendingFrame, arrival: ReplyArrival) -> None:
        if arrival.reply is None:  # a malformed answer ends the window, unusable
            pending.closed = True
            return
        if pending.closed:
            self.replies_late += 1
            return
        pending.closed = True
        self.replies_ok += 1
        self.fresh = (pending, arrival)

    def _lose(self, pending: PendingFrame) -> None:
        if not pending.closed:
            pending.closed = True
            self.replies_missing += 1

    def _unmatched(self, arrival: ReplyArrival) -> None:
        if arrival.reply is not None:
            self.replies_late += 1
