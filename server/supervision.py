"""Supervision of the running session from the server: a task of its own, not the telemetry's.

:class:`RecorderWatch` calls :meth:`ControlService.watchdog` at 50 Hz on the event loop:
when the running session's recorder has failed, the session is faulted (the recorder
also reports a failure through its ``on_error`` callback; this covers a failure raised
before the runner existed, or a callback that was lost).
"""

from __future__ import annotations

import asyncio
import logging

from server.service import ControlService
from server.tasks import BackgroundTask

log = logging.getLogger("orthosis.server")


class RecorderWatch(BackgroundTask):
    """A 50 Hz task that faults a session whose recorder failed.

    Args:
        service: The control service it watches.
        period_s: Time between checks.
    """

    task_name = "recorder-watch"

    def __init__(self, service: ControlService, *, period_s: float = 0.02) -> None:
        super().__init__()
        self.service = service
        self.period_s = period_s

    async def _run(self) -> None:
        while True:
            try:
                self.service.watchdog()
            except Exception:  # keep watching whatever one check did
                log.exception("recorder watch failed")
            await asyncio.sleep(self.period_s)
