"""Supervision of the running session from the server: a task of its own, not the telemetry's.

:class:`RecorderWatch` calls :meth:`ControlService.watchdog` at 50 Hz on the event loop:
when the running session's recorder has failed, the session is faulted (the recorder
also reports a failure through its ``on_error`` callback; this covers a failure raised
before the runner existed, or a callback that was lost).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

from server.service import ControlService

log = logging.getLogger("orthosis.server")


class RecorderWatch:
    """A 50 Hz task that faults a session whose recorder failed.

    Args:
        service: The control service it watches.
        period_s: Time between checks.
    """

    def __init__(self, service: ControlService, *, period_s: float = 0.02) -> None:
        self.service = service
        self.period_s = period_s
        self._task: asyncio.Task[None] | None = None

    def start(self) -> None:
        """Start the task on the running loop."""
        self._task = asyncio.get_running_loop().create_task(self._run(), name="recorder-watch")

    async def stop(self) -> None:
        """Cancel the task."""
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None

    async def _run(self) -> None:
        while True:
            try:
                self.service.watchdog()
            except Exception:  # keep watching whatever one check did
                log.exception("recorder watch failed")
            await asyncio.sleep(self.period_s)
