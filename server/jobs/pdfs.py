"""PDF reports made in worker processes of their own, within bounds.

Rendering a report (matplotlib) is a second of Python per page. In a thread of the
server it held one of the route threads and took turns with the event loop for the
interpreter lock: with sixteen reports asked for at once, Stop answered after 5.45 s.
So :class:`PdfJobs` renders in a small pool of worker processes (``spawn``, at the
server's own priority: at ``nice`` 19, and even 5, a report beside two CPU-bound
programs and a test run took over 14 s), started on the first report (each loads
matplotlib once, as it starts);
:data:`PDF_WORKERS` at once, and admits at most :data:`PDF_WAITING` more to wait; a
request beyond answers 429 with ``Retry-After`` at once
(:class:`~server.errors.BusyError`) instead of queueing.

The functions run there are the report modules' own (``sessions.reports``), given plain
data (records, dicts, arrays): nothing of the server crosses to the worker.

Concurrency: :meth:`PdfJobs.render` is awaited on the event loop; admission is
thread-safe.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from server.errors import BusyError

PDF_WORKERS = 2
"""Reports rendered at once (each in a worker process)."""

PDF_WAITING = 2
"""Reports that may wait for a worker; a request beyond answers 429."""

RETRY_AFTER_S = 2

PR_SET_PDEATHSIG = 1
"""prctl(2) option: the signal a process gets when its parent ends."""


def _start_worker() -> None:
    """Worker start-up: ended with the server, and the report modules (and matplotlib) loaded before the first job.

    A worker whose server died without shutting the pool down (killed) would stay behind:
    Linux sends it SIGTERM when its parent ends (``PR_SET_PDEATHSIG``).
    """
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() == 1:  # the server ended before the call: end now
            os._exit(0)
    import sessions.reports.progress_pdf
    import sessions.reports.session_pdf  # noqa: F401


class PdfJobs:
    """Renders PDFs in worker processes: ``workers`` at once, ``waiting`` more queued.

    Args:
        workers: Worker processes (started on first use).
        waiting: Jobs admitted beyond the running ones.
    """

    def __init__(self, *, workers: int = PDF_WORKERS, waiting: int = PDF_WAITING) -> None:
        self.workers = workers
        self.capacity = workers + waiting
        self.admitted = 0
        """Reports being rendered or waiting now."""
        self._lock = threading.Lock()
        self._pool: ProcessPoolExecutor | None = None

    def _executor(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                ctx = multiprocessing.get_context("spawn")
                self._pool = ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_start_worker)
            return self._pool

    async def render(self, make: Callable[..., bytes], *args: Any) -> bytes:
        """``make(*args)`` in a worker process: the PDF's bytes.

        Raises:
            BusyError: As many reports as the bound are being made or waiting.
        """
        with self._lock:
            if self.admitted >= self.capacity:
                raise BusyError(
                    f"{self.capacity} PDF reports are being made or waiting; try again shortly", RETRY_AFTER_S
                )
            self.admitted += 1
        try:
            try:
                return await asyncio.get_running_loop().run_in_executor(self._executor(), make, *args)
            except BrokenProcessPool:  # a worker died (killed): a new pool, once
                self._discard_pool()
                return await asyncio.get_running_loop().run_in_executor(self._executor(), make, *args)
        finally:
            with self._lock:
                self.admitted -= 1

    def _discard_pool(self, *, wait: bool = False) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=wait, cancel_futures=True)

    def shutdown(self) -> None:
        """Stop the workers (their jobs are cancelled)."""
        self._discard_pool(wait=True)
