"""A task of the server's event loop, started by the lifespan and cancelled at shutdown."""

from __future__ import annotations

import asyncio
import contextlib


class BackgroundTask:
    """Runs :meth:`_run` as one asyncio task between :meth:`start` and :meth:`stop`."""

    task_name = "background"

    def __init__(self) -> None:
        self._task: asyncio.Task[None] | None = None

    def start(self) -> None:
        """Start the task on the running loop."""
        self._task = asyncio.get_running_loop().create_task(self._run(), name=self.task_name)

    async def stop(self) -> None:
        """Cancel the task and wait for it to end."""
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None

    async def _run(self) -> None:
        raise NotImplementedError
