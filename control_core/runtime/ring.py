"""The shared-memory ring that carries samples from the control process to its parent.

One row of :data:`~control_core.contract.SAMPLE_FIELDS` (all float64) per tick and a
write counter. The loop writes a row, then advances the counter (single writer, so a
reader never sees a counter ahead of its row); the parent reads every row up to the
counter. No pickling and no extra thread on the loop's side: a write is a numpy row
assignment.

The ring holds :data:`RING_ROWS` ticks (65 s at 1 kHz): a reader further behind than
that loses the oldest rows, and counts them.
"""

from __future__ import annotations

import queue
from multiprocessing.context import BaseContext
from multiprocessing.sharedctypes import Synchronized
from typing import Any

import numpy as np

from control_core.contract import FIELD_INDEX, SAMPLE_FIELDS, Event, EventKind, Sample

RING_ROWS = 65536
"""Ticks the ring holds before the parent must have read them."""

N_FIELDS = len(SAMPLE_FIELDS)
_FLAGS = FIELD_INDEX["flags"]


def row_sample(row: list[float]) -> Sample:
    """A ring row (all float64) as the loop's sample tuple (tick and flags as ints)."""
    return (int(row[0]), *row[1:_FLAGS], int(row[_FLAGS]))  # type: ignore[return-value]


class SampleRing:
    """The ring's shared memory: created by the parent, written by the child.

    Pass it to the child as a ``Process`` argument (its shared memory handles pickle only
    while the child is spawned), and call :meth:`writer` there.
    """

    def __init__(self, ctx: BaseContext) -> None:
        self._buffer: Any = ctx.RawArray("d", RING_ROWS * N_FIELDS)
        self._counter: Synchronized[int] = ctx.Value("q", 0, lock=False)
        self._rows: np.ndarray | None = None

    def __getstate__(self) -> dict[str, Any]:
        return {"_buffer": self._buffer, "_counter": self._counter, "_rows": None}

    @property
    def rows(self) -> np.ndarray:
        """The (RING_ROWS, N_FIELDS) float64 view of the shared buffer."""
        if self._rows is None:
            self._rows = np.frombuffer(self._buffer, dtype=np.float64).reshape(RING_ROWS, N_FIELDS)
        return self._rows

    @property
    def written(self) -> int:
        """Rows written so far (the next row's number)."""
        return int(self._counter.value)

    def writer(self) -> RingWriter:
        """The child's side: ``put_nowait`` as the loop expects of a queue."""
        return RingWriter(self)

    def read(self, start: int, end: int) -> list[list[float]]:
        """Rows ``start`` to ``end - 1`` (all still in the ring) as lists."""
        idx = np.arange(start, end) % RING_ROWS
        rows: list[list[float]] = self.rows[idx].tolist()
        return rows

    def latest(self) -> Sample | None:
        """The last row written, or None when none is (or it is being overwritten now)."""
        n = self.written
        if n == 0:
            return None
        row = self.rows[(n - 1) % RING_ROWS].tolist()
        if int(row[0]) != n - 1:
            return None
        return row_sample(row)


class RingWriter:
    """Writes samples into a :class:`SampleRing` (one writer)."""

    def __init__(self, ring: SampleRing) -> None:
        self._rows = ring.rows
        self._counter = ring._counter
        self._n = 0

    def put_nowait(self, item: Sample, /) -> None:
        """Write one sample; never blocks (the oldest row is overwritten)."""
        self._rows[self._n % RING_ROWS] = item
        self._n += 1
        # The row is complete before the counter says so (single writer).
        self._counter.value = self._n


class RingReader:
    """The parent's side: every row the child wrote, once, in order, into a bounded queue.

    Rows overwritten before they were read (the parent fell more than ``RING_ROWS`` behind)
    and samples a full queue refused are counted in :attr:`dropped`; a refusal also
    queues one QUEUE_OVERFLOW event per drain. Used by one thread.
    """

    def __init__(self, ring: SampleRing) -> None:
        self.ring = ring
        self.read_n = 0
        """Rows taken so far (the next row to read)."""
        self.dropped = 0
        self.last: Sample | None = None
        """The newest sample taken (None before the first)."""

    def drain(self, samples: queue.Queue[Sample], events: queue.Queue[Event]) -> Sample | None:
        """Move the rows written since the last call; the newest of them (None when none)."""
        n = self.ring.written
        start = self.read_n
        if n - start > RING_ROWS:
            self.dropped += n - start - RING_ROWS
            start = n - RING_ROWS
        if n == start:
            return None
        rows = self.ring.read(start, n)
        put = samples.put_nowait
        full = False
        sample: Sample | None = None
        for r in rows:
            sample = row_sample(r)
            try:
                put(sample)
            except queue.Full:
                self.dropped += 1
                full = True
        self.last = sample
        if full:
            events.put(Event(EventKind.QUEUE_OVERFLOW, int(rows[-1][0]), rows[-1][1], "sample queue full"))
        self.read_n = n
        return sample
