"""What an emulated motor received and answered, frame by frame (tests read it back)."""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

import can

FRAME_LOG_LENGTH = 20_000
"""Frames kept (the newest); 20 s of a session at 1 kHz."""


class FrameRecord(NamedTuple):
    """One frame the emulator received, and its answer.

    Attributes:
        frame_index: Frames addressed to this motor before it (the driver's ``seq``).
        command_timestamp_s: The frame's bus timestamp (``time.time()`` when it was sent).
        reply_data: The answer's data (malformed ones included), None when unanswered.
        reply_timestamp_s: The answer's bus timestamp, None when unanswered.
    """

    frame_index: int
    command_timestamp_s: float
    reply_data: bytes | None
    reply_timestamp_s: float | None


class FrameLog:
    """The last :data:`FRAME_LOG_LENGTH` frames and their answers, oldest first.

    Not locked: the emulator's lock guards it.
    """

    def __init__(self, length: int = FRAME_LOG_LENGTH) -> None:
        self._records: deque[FrameRecord] = deque(maxlen=length)
        self.received = 0
        """Frames added so far: the index of the next one (the driver's ``seq``)."""

    def add(self, command_timestamp_s: float, reply: can.Message | None) -> None:
        """The next frame, sent at ``command_timestamp_s``, and its answer (None: unanswered)."""
        index = self.received
        self.received += 1
        if reply is None:
            self._records.append(FrameRecord(index, command_timestamp_s, None, None))
        else:
            self._records.append(FrameRecord(index, command_timestamp_s, bytes(reply.data), reply.timestamp))

    def find(self, index: int) -> FrameRecord | None:
        """The record of frame ``index``, None when it is not (or no longer) kept."""
        for record in reversed(self._records):
            if record.frame_index == index:
                return record
            if record.frame_index < index:
                break
        return None
