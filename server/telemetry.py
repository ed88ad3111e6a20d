"""The telemetry broadcaster: one task reads the live state and fans it out.

:class:`TelemetryHub` runs as one asyncio task on the server's event loop. Every
``1 / rate_hz`` s (50 Hz) it reads :meth:`ControlService.live_state` (the runner's
snapshot, never the loop itself), serialises it once and puts the text into each
subscriber's small queue; a subscriber that does not keep up loses the oldest
messages, never slows the others down. About once a second it recomputes the loop's
timing statistics (a cheap read of the runner's figures, in a worker thread) and
sends them as a ``{"type": "timing", ...}`` message.

The running RMSE comes from the recorder's summary of the samples committed so far
(exact over every sample, about 0.1 s behind).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from typing import Any

from server.tasks import BackgroundTask
from sessions.control.service import ControlService

log = logging.getLogger("orthosis.server")

SUBSCRIBER_QUEUE = 8
"""Messages a slow subscriber may lag behind before the oldest are dropped."""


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
        self._subscribers: set[asyncio.Queue[str]] = set()
        self.messages_sent = 0
        super().__init__()

    async def stop(self) -> None:
        """Cancel the task and wake every subscriber with an end marker."""
        await super().stop()
        for q in list(self._subscribers):
            self._offer(q, "")

    def subscribe(self) -> asyncio.Queue[str]:
        """A queue receiving every message (an empty string means: the server stops)."""
        q: asyncio.Queue[str] = asyncio.Queue(maxsize=SUBSCRIBER_QUEUE)
        self._subscribers.add(q)
        return q

    def unsubscribe(self, q: asyncio.Queue[str]) -> None:
        """Stop delivering to ``q``."""
        self._subscribers.discard(q)

    @property
    def subscribers(self) -> int:
        """Connected subscribers."""
        return len(self._subscribers)

    @staticmethod
    def _offer(q: asyncio.Queue[str], text: str) -> None:
        if q.full():
            with contextlib.suppress(asyncio.QueueEmpty):
                q.get_nowait()
        q.put_nowait(text)

    def _publish(self, message: dict[str, Any]) -> None:
        if not self._subscribers:
            return
        text = json.dumps(message, separators=(",", ":"), allow_nan=False)
        for q in self._subscribers:
            self._offer(q, text)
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
