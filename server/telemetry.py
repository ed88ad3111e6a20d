"""The telemetry broadcaster: one task reads the live state and fans it out.

:class:`TelemetryHub` runs as one asyncio task on the server's event loop. Every
``1 / rate_hz`` s (50 Hz) it reads :meth:`ControlService.live_state` (the runner's
snapshot, never the loop itself), serialises it once (numbered: ``seq``) and puts it into each
subscriber's small queue; a subscriber that does not keep up loses the oldest
messages, never slows the others down. About once a second it recomputes the loop's
timing statistics (a cheap read of the runner's figures, in a worker thread) and
sends them as a ``{"type": "timing", ...}`` message.

A queue on the server is not all a slow reader waits behind: the socket's buffers, in
the kernel and in the browser, hold seconds of messages (a client reading at 10 Hz was
20 s behind after 25 s). So a client may acknowledge what it has read, and
:class:`Delivery` then sends it at most :data:`ACK_WINDOW` messages it has not
acknowledged, the newest state and timing waiting for the next acknowledgement: what
it reads is never older than those few messages.

The running RMSE comes from the recorder's summary of the samples committed so far
(exact over every sample, about 0.1 s behind).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections import deque
from typing import Any, NamedTuple

from server.tasks import BackgroundTask
from sessions.control.service import ControlService

log = logging.getLogger("orthosis.server")

SUBSCRIBER_QUEUE = 8
"""Messages a slow subscriber may lag behind before the oldest are dropped."""

ACK_WINDOW = 2
"""Messages a client that acknowledges may have unacknowledged: 40 ms of states at 50 Hz;
a client reading every 100 ms sees states at most about 0.2 s old."""


class Message(NamedTuple):
    """One telemetry message, serialised once for every subscriber."""

    kind: str
    """``state`` or ``timing``; empty: the server stops."""
    seq: int
    """Its number in the hub's sequence (the ``seq`` field of its JSON)."""
    text: str


STOPPING = Message("", 0, "")
"""What a subscriber's queue receives when the server stops."""


class Delivery:
    """Which messages one socket is sent, and when (no I/O: the route sends them).

    A client that has never acknowledged gets every message as it comes. Once it sends
    an acknowledgement (the ``seq`` of a message it has read), it has at most ``window``
    messages unacknowledged; beyond, the newest message of each kind waits, replacing
    the one before it, until an acknowledgement makes room.
    """

    def __init__(self, window: int = ACK_WINDOW) -> None:
        self.window = window
        self.acknowledging = False
        self._in_flight: deque[int] = deque()
        self._waiting: dict[str, Message] = {}

    def offer(self, message: Message) -> None:
        """A new message from the hub: it replaces a waiting one of its kind."""
        self._waiting.pop(message.kind, None)
        self._waiting[message.kind] = message

    def acknowledge(self, seq: int) -> None:
        """The client has read every message up to number ``seq``."""
        self.acknowledging = True
        while self._in_flight and self._in_flight[0] <= seq:
            self._in_flight.popleft()

    def due(self) -> list[Message]:
        """The messages to send now, oldest first (counted as sent)."""
        out: list[Message] = []
        while self._waiting and (not self.acknowledging or len(self._in_flight) < self.window):
            kind = next(iter(self._waiting))
            message = self._waiting.pop(kind)
            if self.acknowledging:
                self._in_flight.append(message.seq)
            out.append(message)
        return out


def acknowledged_seq(text: str | None) -> int | None:
    """The ``seq`` of a client's ``{"type": "ack", "seq": N}``; None for anything else."""
    if not text:
        return None
    try:
        message = json.loads(text)
    except ValueError:
        return None
    if not isinstance(message, dict) or message.get("type") != "ack":
        return None
    seq = message.get("seq")
    return seq if isinstance(seq, int) and not isinstance(seq, bool) else None


class TelemetryHub(BackgroundTask):
    """Fan-out of the live state to WebSocket subscribers.

    Args:
        service: Where the state comes from.
        rate_hz: State messages per second.
        timing_period_s: Interval of the timing messages.

    Concurrency: everything runs on the event loop, except the timing refresh.
    """

    task_name = "telemetry-hub"

    def __init__(self, service: ControlService, *, rate_hz: float = 50.0, timing_period_s: float = 1.0) -> None:
        self.service = service
        self.period_s = 1.0 / rate_hz
        self.timing_period_s = timing_period_s
        self._subscribers: set[asyncio.Queue[Message]] = set()
        self.messages_sent = 0
        self._seq = 0
        super().__init__()

    async def stop(self) -> None:
        """Cancel the task and wake every subscriber with an end marker."""
        await super().stop()
        for q in list(self._subscribers):
            self._offer(q, STOPPING)

    def subscribe(self) -> asyncio.Queue[Message]:
        """A queue receiving every message (:data:`STOPPING` when the server stops)."""
        q: asyncio.Queue[Message] = asyncio.Queue(maxsize=SUBSCRIBER_QUEUE)
        self._subscribers.add(q)
        return q

    def unsubscribe(self, q: asyncio.Queue[Message]) -> None:
        """Stop delivering to ``q``."""
        self._subscribers.discard(q)

    @property
    def subscribers(self) -> int:
        """Connected subscribers."""
        return len(self._subscribers)

    @staticmethod
    def _offer(q: asyncio.Queue[Message], message: Message) -> None:
        if q.full():
            with contextlib.suppress(asyncio.QueueEmpty):
                q.get_nowait()
        q.put_nowait(message)

    def _publish(self, message: dict[str, Any]) -> None:
        if not self._subscribers:
            return
        self._seq += 1
        text = json.dumps({**message, "seq": self._seq}, separators=(",", ":"), allow_nan=False)
        for q in self._subscribers:
            self._offer(q, Message(str(message["type"]), self._seq, text))
        self.messages_sent += 1

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        next_s = loop.time()
        next_timing_s = next_s
        timing_job: asyncio.Future[dict[str, Any]] | None = None
        while True:
            next_s += self.period_s
            try:
                if timing_job is None and loop.time() >= next_timing_s:
                    next_timing_s += self.timing_period_s
                    timing_job = asyncio.ensure_future(asyncio.to_thread(self.service.refresh_timing))
                if timing_job is not None and timing_job.done():
                    timing = timing_job.result()
                    timing_job = None
                    self._publish({"type": "timing", "wall_time_s": time.time(), **timing})
                state = self.service.live_state()
                self._publish({"type": "state", **state})
            except Exception:  # keep broadcasting whatever one tick did
                log.exception("telemetry tick failed")
                timing_job = None
            delay = next_s - loop.time()
            if delay < -self.period_s:
                next_s = loop.time()
            await asyncio.sleep(max(0.0, delay))
