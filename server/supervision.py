"""Supervision from the server: tasks of their own, not the telemetry's.

:class:`RecorderWatch` calls :meth:`ControlService.watchdog` at 50 Hz on the event loop:
when the running session's recorder has failed, the session is faulted (the recorder
also reports a failure through its ``on_error`` callback; this covers a failure raised
before the runner existed, or a callback that was lost).

:class:`EstopWatch` checks the e-stop listener's process ten times a second and
restarts it when it has died or hung (:meth:`server.estop.process.EstopProcess.check`).
"""

from __future__ import annotations

import asyncio
import logging

from server.estop.process import EstopProcess
from server.tasks import BackgroundTask
from sessions.control.service import ControlService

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


class EstopWatch(BackgroundTask):
    """A 10 Hz task that restarts a dead or hung e-stop listener.

    Args:
        listener: The listener's process.
        period_s: Time between checks.
    """

    task_name = "estop-watch"

    def __init__(self, listener: EstopProcess, *, period_s: float = 0.1) -> None:
        super().__init__()
        self.listener = listener
        self.period_s = period_s

    async def _run(self) -> None:
        while True:
            try:
                await asyncio.to_thread(self.listener.check)
            except Exception:  # keep watching whatever one check did
                log.exception("e-stop listener watch failed")
            await asyncio.sleep(self.period_s)
