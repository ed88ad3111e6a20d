"""Where the control loop puts its samples and events, and how many samples may wait."""

from __future__ import annotations

from typing import Protocol

from control_core.contract import Event, Sample

SAMPLE_QUEUE_SIZE = 60_000
"""Samples a loop may queue ahead of the recorder by default (60 s at 1 kHz)."""


class SampleSink(Protocol):
    """Where the loop puts each tick's sample: never blocks, raises ``queue.Full`` when full."""

    def put_nowait(self, item: Sample, /) -> None: ...


class EventSink(Protocol):
    """Where the loop puts events (rare; must not block for long)."""

    def put(self, item: Event, /) -> None: ...
