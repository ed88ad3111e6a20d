"""Cutting the recorder's batches into chunk rows, growing the open chunk in place.

At real-time pace the recorder commits every 0.1 s, i.e. batches of ~100 samples. As
rows of their own they would be ~2 KB each, and SQLite fits only one such row in a
4 KB page: the file came out at 2.4 MB per minute instead of 1.3 MB. So the last
chunk of a session stays *open*: the next batch, if its ticks continue it, is appended
to it and the row is rewritten (an upsert on ``(session_id, chunk_index)``) until it
holds ``chunk_ticks`` samples; then a new chunk starts. Every commit still stores all
samples received so far (crash safety is unchanged); the cost is re-packing the open
chunk (at most ``chunk_ticks`` samples) at each commit, about 1 % of a core at 1 kHz.

A tick gap closes the open chunk (chunks hold contiguous ticks only).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sessions.models import SessionSummary, SummaryAccumulator
from sessions.storage.layout import FloatArray, chunk_stats, pack_chunk, split_runs
from sessions.storage.sql import NumberedChunk


@dataclass(frozen=True, slots=True)
class AssemblyPlan:
    """The rows one batch writes, and the assembler state once they are committed.

    Attributes:
        chunks: Rows to upsert (new chunks and the rewritten open chunk).
        summary: Session summary including this batch.
    """

    chunks: list[NumberedChunk]
    summary: SessionSummary
    _open_block: FloatArray | None
    _open_index: int
    _next_index: int
    _closed: SummaryAccumulator


class ChunkAssembler:
    """Keeps the open chunk and the summary of the closed ones.

    Args:
        period_s: The session's loop period.
        chunk_ticks: Largest chunk size.
        next_index: First free chunk index of the session.
    """

    def __init__(self, period_s: float, chunk_ticks: int, next_index: int) -> None:
        self.period_s = period_s
        self.chunk_ticks = chunk_ticks
        self._open_block: FloatArray | None = None
        self._open_index = -1
        self._next_index = next_index
        self._closed = SummaryAccumulator(period_s=period_s)

    def plan(self, block: FloatArray) -> AssemblyPlan:
        """Pack a batch (rows of ``samples_to_block``); nothing changes until commit."""
        limit = self.chunk_ticks
        closed = replace(self._closed)
        open_block, open_index, next_index = self._open_block, self._open_index, self._next_index
        dirty: dict[int, FloatArray] = {}
        for run in split_runs(block):
            pos = 0
            while pos < len(run):
                continues = open_block is not None and len(open_block) < limit and run[pos, 0] == open_block[-1, 0] + 1
                if continues and open_block is not None:
                    take = min(limit - len(open_block), len(run) - pos)
                    open_block = np.concatenate((open_block, run[pos : pos + take]))
                else:
                    if open_block is not None:
                        closed.add(chunk_stats(open_block))
                    take = min(limit, len(run) - pos)
                    open_block = run[pos : pos + take]
                    open_index, next_index = next_index, next_index + 1
                dirty[open_index] = open_block
                pos += take
        chunks = [NumberedChunk(i, pack_chunk(b, self.period_s)) for i, b in dirty.items()]
        running = replace(closed)
        if open_block is not None:
            stats = next((c.chunk.stats for c in chunks if c.chunk_index == open_index), None)
            running.add(stats or chunk_stats(open_block))
        return AssemblyPlan(chunks, running.summary(), open_block, open_index, next_index, closed)

    def commit(self, plan: AssemblyPlan) -> None:
        """Adopt the state of a plan whose rows were committed."""
        self._open_block = plan._open_block
        self._open_index = plan._open_index
        self._next_index = plan._next_index
        self._closed = plan._closed
