"""CAN trace files of a run, written with python-can's own ``can.Logger``.

The suffix of the path picks the format (``.asc``, ``.blf``, ``.log``, ...), so a lab
engineer opens the trace in their usual tools. Frames are queued by the control thread
and written by a thread of the recorder's own, so file I/O never runs in the loop.
"""

from __future__ import annotations

import logging
import os
import queue
import threading

import can

_log = logging.getLogger(__name__)


class CanTraceRecorder:
    """Writes frames with ``can.Logger`` from its own thread."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self._writer: can.Listener = can.Logger(path)
        self._queue: queue.SimpleQueue[can.Message | None] = queue.SimpleQueue()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"can-trace:{path}", daemon=True)
        self._thread.start()

    def record(self, msg: can.Message) -> None:
        """Queue a frame for the file (never blocks)."""
        self._queue.put(msg)

    def _run(self) -> None:
        try:
            while (msg := self._queue.get()) is not None:
                if self.error is None:
                    try:
                        self._writer.on_message_received(msg)
                    except Exception as exc:  # keep draining; report once
                        self.error = exc
                        _log.exception("CAN trace: writing failed, trace stops here")
        finally:
            self._writer.stop()

    def close(self) -> None:
        """Write what is queued, close the file, end the thread."""
        self._queue.put(None)
        self._thread.join(timeout=5.0)
        if self._thread.is_alive():
            _log.warning("CAN trace: writer thread did not finish within 5 s")
