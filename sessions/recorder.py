"""The recorder thread: from the control loop's queues to the store.

The loop never waits for the recorder: it ``put_nowait``s sample tuples (in
:data:`SAMPLE_FIELDS` order) into a bounded ``queue.Queue`` and events
(:class:`~control_core.contract.Event`) into a second queue (or the same one;
the recorder tells them apart by type). The recorder

- drains the queues every ``poll_interval_s`` (it sleeps in between rather than
  waking up for each sample, so it takes the GIL ~50 times a second, not 1000);
- cuts the samples into chunks of contiguous ticks (at most ``chunk_ticks``; the last
  one grows in place, see :mod:`sessions.storage.assembler`) and writes them, their plot
  overview, the pending events and the running summary in one transaction per batch,
  as soon as ``chunk_ticks`` samples are pending or the oldest pending sample has
  waited ``flush_interval_s`` (0.1 s: a SIGKILL loses at most ~0.1 s plus one poll
  interval plus one commit);
- on the END event drains what is left, writes it, then the END event, and finishes
  the session with the status, reason and loop timing of the END event's data; then
  stops;
- when its loop refused to start (:meth:`Recorder.refuse`), closes the session
  ``refused`` with the refusal as its reason (the row stays: nothing undoes a start).

When a write fails (``sqlite3.OperationalError``: disk full, read-only file...) the
recorder does not raise: it keeps the error text in :attr:`Recorder.error`, sets
:attr:`Recorder.failed`, calls ``on_error(text)``, tries to store a RECORDER_ERROR
event, and from then on keeps draining the queues (so the loop never blocks) while
discarding samples, counted in :attr:`RecorderStats.samples_dropped`. The owner should
stop the loop when ``failed`` is set; at the END event the recorder tries to finish
the session as ``faulted`` ("recording failed: ..."). These closing writes may use the
space the store keeps in reserve for them (:mod:`sessions.storage.reserve`), so a full
disk still ends with the real reason in the session's row. If even that write fails
the session stays ``running`` in the file and the next start's
``SessionStore.mark_unfinished_aborted()`` marks it aborted with its samples.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from control_core.contract import Event, EventKind
from sessions.models import SessionSummary
from sessions.status import OPEN_STATUSES, SessionStatus, StoreEventKind
from sessions.storage.assembler import ChunkAssembler
from sessions.storage.layout import samples_to_block
from sessions.store import SessionStore

log = logging.getLogger(__name__)

STOPPED_WITHOUT_END = "recorder stopped before the session's END event"


@dataclass(frozen=True, slots=True)
class RecorderStats:
    """Counters of a recorder (a snapshot).

    Attributes:
        samples_received: Samples taken from the queue.
        samples_written: Samples committed to the file.
        samples_dropped: Samples discarded after a write failure.
        chunks_written: Chunk rows written (a growing open chunk counts at each rewrite).
        events_written: Events committed.
        commits: Batch transactions committed.
        gaps: Breaks in the tick sequence seen in the samples received.
        missing_ticks: Ticks missing in those breaks.
        last_tick: Last tick received (-1 before the first).
        last_t_s: ``t_s`` of that sample.
        max_commit_s: Longest batch transaction.
    """

    samples_received: int = 0
    samples_written: int = 0
    samples_dropped: int = 0
    chunks_written: int = 0
    events_written: int = 0
    commits: int = 0
    gaps: int = 0
    missing_ticks: int = 0
    last_tick: int = -1
    last_t_s: float = 0.0
    max_commit_s: float = 0.0


class Recorder:
    """Records one running session from the loop's queues, on its own thread.

    Args:
        store: The store (its writer connection is shared under its lock).
        session_id: A session in status ``running`` (see ``SessionStore.create_session``).
        samples_queue: Where the loop puts sample tuples.
        events_queue: Where the loop puts events; None when they come on
            ``samples_queue`` too.
        chunk_ticks: Largest chunk (and batch) size in samples.
        flush_interval_s: Longest time a received sample waits before its commit.
        poll_interval_s: Sleep between drains of an empty queue (also the latency of
            events and of the END event).
        on_error: Called once, on the recorder thread, with the error text when a
            write fails. Keep it short and non-blocking (e.g. ask the loop to stop).

    Concurrency: :meth:`start`, :meth:`request_stop`, :meth:`join` and the read-only
    properties may be called from any thread; everything else runs on the recorder's
    thread.
    """

    def __init__(
        self,
        store: SessionStore,
        session_id: int,
        samples_queue: queue.Queue[Any],
        events_queue: queue.Queue[Any] | None = None,
        *,
        chunk_ticks: int = 1000,
        flush_interval_s: float = 0.1,
        poll_interval_s: float = 0.02,
        on_error: Callable[[str], None] | None = None,
    ) -> None:
        if chunk_ticks < 1 or flush_interval_s <= 0 or poll_interval_s <= 0:
            raise ValueError("chunk_ticks, flush_interval_s and poll_interval_s must be positive")
        self.store = store
        self.session_id = session_id
        self._samples_q = samples_queue
        self._events_q = events_queue
        self._chunk_ticks = chunk_ticks
        self._flush_interval_s = flush_interval_s
        self._poll_s = poll_interval_s
        self._on_error = on_error
        self.failed = threading.Event()
        """Set when a write failed (the loop should then stop the session safely)."""
        self.finished = threading.Event()
        """Set when the thread has ended (after END, a stop request or a failure)."""
        self.error: str | None = None
        """Text of the first error, None while all is well."""
        self.final_status: SessionStatus | None = None
        """Status the session was finished with (None until then, or if that failed)."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"recorder-{session_id}", daemon=True)
        self._stats = RecorderStats()
        self._stats_lock = threading.Lock()
        self._pending: list[Any] = []
        self._pending_since = 0.0
        self._events: list[Event] = []
        self._end: Event | None = None
        self._refusal: str | None = None
        self._assembler = ChunkAssembler(0.001, chunk_ticks, 0)
        self._summary = SessionSummary()

    # -- control (any thread) --------------------------------------------------------

    def start(self) -> None:
        """Claim the session and start the thread.

        Raises:
            NotFoundError: No such session.
            StoreError: The session is not running or already has a recorder.
        """
        period_s, next_chunk = self.store.claim_recording(self.session_id)
        self._assembler = ChunkAssembler(period_s, self._chunk_ticks, next_chunk)
        self._thread.start()

    def request_stop(self) -> None:
        """Drain what is queued, write it and stop, without waiting for END.

        The session is then finished as ``aborted`` ("recorder stopped before the
        session's END event"). Use it when the loop died without sending END.
        """
        self._stop.set()

    def refuse(self, reason: str) -> None:
        """The loop refused to start: stop, and close the session ``refused`` with ``reason``."""
        self._refusal = reason
        self._stop.set()

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the thread to end; returns True when it has."""
        if self._thread.is_alive():
            self._thread.join(timeout)
        return self.finished.is_set()

    @property
    def stats(self) -> RecorderStats:
        """A snapshot of the counters."""
        with self._stats_lock:
            return self._stats

    @property
    def summary(self) -> SessionSummary:
        """Summary metrics of the samples committed so far."""
        return self._summary

    # -- thread ----------------------------------------------------------------------

    def _run(self) -> None:
        try:
            while True:
                try:
                    _, more = self._drain()
                    if self._end is not None or self._stop.is_set():
                        break
                    if self._flush_due():
                        self._flush()
                    elif not more:
                        # Sleep rather than block on get(): one wake-up per poll
                        # interval instead of one per sample (less GIL traffic
                        # next to the 1 kHz loop). request_stop() wakes it early.
                        self._stop.wait(self._poll_s)
                except Exception as exc:  # a bug must not kill the thread silently
                    self._fail(exc, "recorder")
                    self._stop.wait(self._poll_s)
            self._drain_rest()
            self._flush()
            self._finish()
        except Exception as exc:
            self._fail(exc, "recorder")
        finally:
            self.store.release_recording(self.session_id)
            self.finished.set()

    def _take(self, item: Any) -> None:
        if isinstance(item, Event):
            if item.kind == EventKind.END:
                self._end = item
            else:
                self._events.append(item)
            return
        if not self._pending:
            self._pending_since = time.monotonic()
        self._pending.append(item)

    def _drain(self) -> tuple[bool, bool]:
        """Take up to one batch of samples and every queued event, without waiting.

        Returns:
            Whether anything was taken, and whether the samples queue may hold more.
        """
        got = more = False
        get = self._samples_q.get_nowait
        try:
            for _ in range(max(1, self._chunk_ticks - len(self._pending))):
                self._take(get())
                got = True
            more = True
        except queue.Empty:
            pass
        if self._events_q is not None:
            try:
                while True:
                    self._take(self._events_q.get_nowait())
                    got = True
            except queue.Empty:
                pass
        return got, more

    def _drain_rest(self) -> None:
        # Everything the loop put before END is in the queues by now.
        while True:
            got, _ = self._drain()
            if len(self._pending) >= self._chunk_ticks:
                self._flush()
            if not got:
                return

    def _flush_due(self) -> bool:
        if self._events or len(self._pending) >= self._chunk_ticks:
            return True
        return bool(self._pending) and time.monotonic() - self._pending_since >= self._flush_interval_s

    def _flush(self) -> None:
        samples, self._pending = self._pending, []
        events, self._events = self._events, []
        self._count_received(samples)
        if self.failed.is_set():
            self._update(samples_dropped=self._stats.samples_dropped + len(samples))
            return
        if not samples and not events:
            return
        try:
            plan = self._assembler.plan(samples_to_block(samples)) if samples else None
            chunks = plan.chunks if plan else []
            started = time.perf_counter()
            self.store.write_batch(self.session_id, chunks, events, plan.summary if plan else None)
            elapsed = time.perf_counter() - started
        except Exception as exc:
            self._update(samples_dropped=self._stats.samples_dropped + len(samples))
            self._fail(exc, "writing samples")
            return
        if plan is not None:
            self._assembler.commit(plan)
            self._summary = plan.summary
        s = self._stats
        self._update(
            samples_written=s.samples_written + len(samples),
            chunks_written=s.chunks_written + len(chunks),
            events_written=s.events_written + len(events),
            commits=s.commits + 1,
            max_commit_s=max(s.max_commit_s, elapsed),
        )

    def _count_received(self, samples: list[Any]) -> None:
        if not samples:
            return
        s = self._stats
        gaps, missing, last = s.gaps, s.missing_ticks, s.last_tick
        for sample in samples:
            tick = int(sample[0])
            if last >= 0 and tick != last + 1:
                gaps += 1
                missing += max(0, tick - last - 1)
            last = tick
        self._update(
            samples_received=s.samples_received + len(samples),
            gaps=gaps,
            missing_ticks=missing,
            last_tick=last,
            last_t_s=float(samples[-1][1]),
        )

    def _update(self, **changes: Any) -> None:
        with self._stats_lock:
            self._stats = replace(self._stats, **changes)

    def _finish(self) -> None:
        end = self._end
        timing: dict[str, Any]
        if end is None and self._refusal is not None:
            status, reason, timing = SessionStatus.REFUSED, self._refusal, {}
        elif end is None:
            status, reason, timing = SessionStatus.ABORTED, STOPPED_WITHOUT_END, {}
        else:
            data = end.data or {}
            timing = data.get("timing") or {}
            reason = str(data.get("reason") or end.reason or "")
            try:
                status = SessionStatus(data.get("status", SessionStatus.COMPLETED))
            except ValueError:
                status, reason = SessionStatus.FAULTED, f"END event with unknown status; {reason}"
            if status in OPEN_STATUSES:
                status = SessionStatus.FAULTED
        if self.failed.is_set():
            status = SessionStatus.FAULTED
            reason = f"recording failed: {self.error}" + (f"; loop: {reason}" if reason else "")
        try:
            # On a full disk the store frees its reserve for these (sessions.storage.reserve).
            if end is not None:
                self.store.write_final(lambda: self.store.append_events(self.session_id, [end]))
            self.store.write_final(lambda: self.store.finish_session(self.session_id, status, reason, timing=timing))
        except Exception as exc:
            self._fail(exc, "finishing the session")
            return
        self.final_status = status

    def _fail(self, exc: BaseException, context: str) -> None:
        if self.failed.is_set():
            log.warning("session %s: further recorder error (%s): %s", self.session_id, context, exc)
            return
        self.error = f"{context}: {type(exc).__name__}: {exc}"
        self.failed.set()
        log.error("session %s: %s", self.session_id, self.error)
        s = self._stats
        event = Event(
            StoreEventKind.RECORDER_ERROR,
            tick=max(s.last_tick, 0),
            t_s=s.last_t_s,
            reason=self.error,
            data={"samples_written": s.samples_written, "samples_dropped": s.samples_dropped},
        )
        try:
            self.store.write_final(lambda: self.store.append_events(self.session_id, [event]))
        except Exception as again:
            log.error("session %s: could not store the recorder error: %s", self.session_id, again)
        if self._on_error is not None:
            try:
                self._on_error(self.error)
            except Exception:
                log.exception("session %s: on_error callback failed", self.session_id)
