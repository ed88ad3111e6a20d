"""CAN trace files of a run, written with python-can's own ``can.Logger``, in timestamp order.

The suffix of the path picks the format (``.asc``, ``.blf``, ``.log``, ...), so a lab
engineer opens the trace in their usual tools. Frames are queued by the control thread
and written by a thread of the recorder's own, so file I/O never runs in the loop.

A reply can be read well after it was on the bus (a late reply, a slow thread), so the
order in which frames are recorded is not their order on the bus. The writer holds
frames for ``reorder_window_s`` and writes them sorted by their timestamps; at the end it
writes what is left, sorted.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import os
import queue
import threading
import time

import can

_log = logging.getLogger(__name__)

REORDER_WINDOW_S = 0.25
"""How long frames are held for sorting (several times the reply matcher's late horizon)."""


class CanTraceRecorder:
    """Writes frames with ``can.Logger`` from its own thread, sorted by timestamp."""

    def __init__(self, path: str | os.PathLike[str], *, reorder_window_s: float = REORDER_WINDOW_S) -> None:
        self._writer: can.Listener = can.Logger(path)
        self._queue: queue.SimpleQueue[can.Message | None] = queue.SimpleQueue()
        self._window_s = reorder_window_s
        self._held: list[tuple[float, int, can.Message]] = []
        self._order = itertools.count()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"can-trace:{path}", daemon=True)
        self._thread.start()

    def record(self, msg: can.Message) -> None:
        """Queue a frame for the file (never blocks)."""
        self._queue.put(msg)

    def _write_until(self, limit_s: float) -> None:
        while self._held and self._held[0][0] <= limit_s:
            _, _, msg = heapq.heappop(self._held)
            if self.error is None:
                try:
                    self._writer.on_message_received(msg)
                except Exception as exc:  # keep draining; report once
                    self.error = exc
                    _log.exception("CAN trace: writing failed, trace stops here")

    def _run(self) -> None:
        try:
            while True:
                try:
                    msg = self._queue.get(timeout=self._window_s / 2)
                except queue.Empty:
                    self._write_until(time.time() - self._window_s)
                    continue
                if msg is None:
                    break
                heapq.heappush(self._held, (msg.timestamp, next(self._order), msg))
                self._write_until(time.time() - self._window_s)
            self._write_until(float("inf"))
        finally:
            self._writer.stop()

    def close(self) -> None:
        """Write what is queued, close the file, end the thread."""
        self._queue.put(None)
        self._thread.join(timeout=5.0)
        if self._thread.is_alive():
            _log.warning("CAN trace: writer thread did not finish within 5 s")
