"""The recorder thread: real-time feeding, failures that must not crash, stop paths."""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from control_core.contract import Event, EventKind
from sessions import Recorder, SessionStore, StoreError
from sessions.recorder import STOPPED_WITHOUT_END
from sessions.status import SessionStatus, StoreEventKind
from sessions.storage.layout import samples_to_block
from testbed.synthetic import sample_block

PERIOD_S = 0.001


def end_event(tick: int, status: str = "completed", reason: str = "trajectory done") -> Event:
    data = {"status": status, "reason": reason, "timing": {"late_ticks": 0, "max_jitter_s": 1.2e-4}}
    return Event(EventKind.END, tick, tick * PERIOD_S, reason, data)


def produce_in_real_time(samples: list[tuple[Any, ...]], target: queue.Queue[Any], start_tick: int = 0) -> int:
    """Put each sample when its time has come, as the loop would; returns overflows."""
    overflows = 0
    began = time.perf_counter()
    for sample in samples:
        due_s = (sample[0] - start_tick) * PERIOD_S
        while time.perf_counter() - began < due_s:
            time.sleep(0.0005)
        try:
            target.put_nowait(sample)
        except queue.Full:
            overflows += 1
    return overflows


def wait_for(condition: Any, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.005)


def test_recorder_at_1khz_loses_no_tick(store: SessionStore) -> None:
    session_id = store.create_session(None, {"controller": "PID"}, controller="PID")
    samples_q: queue.Queue[Any] = queue.Queue(maxsize=2000)
    events_q: queue.Queue[Any] = queue.Queue(maxsize=100)
    recorder = Recorder(store, session_id, samples_q, events_q)
    recorder.start()
    samples = sample_block(0, 2000)
    events_q.put_nowait(Event(EventKind.START, 0, 0.0, "start"))
    overflows = produce_in_real_time(samples, samples_q)
    events_q.put_nowait(end_event(1999))
    assert recorder.join(5.0)

    assert overflows == 0 and not recorder.failed.is_set() and recorder.error is None
    assert recorder.final_status is SessionStatus.COMPLETED
    stats = recorder.stats
    assert stats.samples_written == 2000 and stats.gaps == 0 and stats.samples_dropped == 0
    assert stats.commits >= 5  # committed every ~0.1 s (~20 times), not once at the end
    assert store.queries.find_gaps(session_id) == []
    window = store.queries.get_samples_window(session_id, 0.0, 10.0)
    np.testing.assert_array_equal(window["tick"], np.arange(2000))
    np.testing.assert_array_equal(window["t_s"], samples_to_block(samples)[:, 1])

    info = store.queries.get_session(session_id)
    assert info.status is SessionStatus.COMPLETED and info.reason == "trajectory done"
    assert info.timing == {"late_ticks": 0, "max_jitter_s": 1.2e-4}
    assert info.summary == recorder.summary
    block = samples_to_block(samples)
    assert info.summary.rmse_rad == pytest.approx(math.sqrt(np.mean((block[:, 2] - block[:, 3]) ** 2)), rel=1e-12)
    assert [e.kind for e in store.queries.list_events(session_id)] == [EventKind.START, EventKind.END]
    # The open chunk grew in place: 2000 samples in 2 rows, not one row per commit.
    assert [h.n for h in store.queries.chunk_headers(session_id)] == [1000, 1000]


def test_one_queue_for_samples_and_events(store: SessionStore) -> None:
    session_id = store.create_session(None, {})
    mixed: queue.Queue[Any] = queue.Queue()
    recorder = Recorder(store, session_id, mixed)
    recorder.start()
    mixed.put(Event(EventKind.START, 0, 0.0))
    for sample in sample_block(0, 3000):
        mixed.put(sample)
        if sample[0] == 1500:
            mixed.put(Event(EventKind.GAIN_LIMIT, 1500, 1.5, "kp at max", {"gain": "kp"}))
    mixed.put(end_event(2999, status="stopped", reason="operator stop"))
    assert recorder.join(5.0)
    info = store.queries.get_session(session_id)
    assert info.status is SessionStatus.STOPPED and info.summary.n_samples == 3000
    events = store.queries.list_events(session_id)
    assert [e.kind for e in events] == [EventKind.START, EventKind.GAIN_LIMIT, EventKind.END]
    assert events[1].data == {"gain": "kp"} and events[1].tick == 1500


def test_tick_gaps_are_counted_and_kept_apart(store: SessionStore) -> None:
    session_id = store.create_session(None, {})
    samples_q: queue.Queue[Any] = queue.Queue()
    events_q: queue.Queue[Any] = queue.Queue()
    recorder = Recorder(store, session_id, samples_q, events_q)
    recorder.start()
    for sample in sample_block(0, 500) + sample_block(600, 400):
        samples_q.put(sample)
    events_q.put(end_event(999))
    assert recorder.join(5.0)
    assert (recorder.stats.gaps, recorder.stats.missing_ticks) == (1, 100)
    assert store.queries.find_gaps(session_id) == [(500, 100)]


def test_read_only_database_fails_safely(store: SessionStore, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """Writes start failing mid-session (as on a file system remounted read-only).

    Tests run as root, for whom chmod does not stop writes, so the writer connection is
    switched to ``PRAGMA query_only``: SQLite then refuses every write with the same
    ``SQLITE_READONLY`` "attempt to write a readonly database" it gives for a file
    opened without write permission.
    """
    session_id = store.create_session(None, {})
    samples_q: queue.Queue[Any] = queue.Queue(maxsize=5000)
    events_q: queue.Queue[Any] = queue.Queue()
    errors: list[str] = []
    recorder = Recorder(store, session_id, samples_q, events_q, on_error=errors.append)
    recorder.start()
    for sample in sample_block(0, 1500):
        samples_q.put(sample)
    wait_for(lambda: recorder.stats.samples_written == 1500)
    store.pragma("query_only", 1)
    caplog.set_level(logging.ERROR, logger="sessions.recorder")
    for sample in sample_block(1500, 3000):
        samples_q.put(sample)
    assert recorder.failed.wait(5.0)
    events_q.put(end_event(4499))
    assert recorder.join(5.0)  # the thread ended normally, nothing raised

    assert errors == [recorder.error] and "readonly" in (recorder.error or "")
    assert "readonly" in caplog.text  # the error event could not be stored: it is logged
    assert samples_q.empty()  # kept draining after the failure
    assert recorder.stats.samples_written == 1500 and recorder.stats.samples_dropped == 3000
    assert recorder.final_status is None  # could not even finish the session

    store.pragma("query_only", 0)  # the next start, with a writable file
    assert store.mark_unfinished_aborted() == [session_id]
    info = store.queries.get_session(session_id)
    assert info.status is SessionStatus.ABORTED and info.summary.n_samples == 1500


def test_full_disk_fails_safely_with_an_event(store: SessionStore) -> None:
    """``max_page_count`` caps the file: SQLite answers SQLITE_FULL, as on a full disk."""
    session_id = store.create_session(None, {})
    samples_q: queue.Queue[Any] = queue.Queue()
    events_q: queue.Queue[Any] = queue.Queue()
    stop_loop = threading.Event()
    recorder = Recorder(store, session_id, samples_q, events_q, on_error=lambda _: stop_loop.set())
    recorder.start()
    events_q.put(Event(EventKind.START, 0, 0.0))
    for sample in sample_block(0, 2000):
        samples_q.put(sample)
    wait_for(lambda: recorder.stats.samples_written == 2000)
    store.pragma("max_page_count", store.pragma("page_count")[0][0] + 3)
    tick = 2000
    while not stop_loop.is_set():  # the "loop" runs until it is told to stop
        assert tick < 200_000, "the recorder never reported the full disk"
        for sample in sample_block(tick, 1000):
            samples_q.put(sample)
        tick += 1000
        time.sleep(0.005)
    events_q.put(end_event(tick - 1, status="stopped", reason="recorder failure"))
    assert recorder.join(5.0)

    assert "full" in (recorder.error or "")
    assert recorder.final_status is SessionStatus.FAULTED
    info = store.queries.get_session(session_id)
    assert info.status is SessionStatus.FAULTED
    assert info.reason.startswith("recording failed: writing samples: OperationalError: database or disk is full")
    assert info.reason.endswith("loop: recorder failure")
    kinds = [e.kind for e in store.queries.list_events(session_id)]
    assert StoreEventKind.RECORDER_ERROR in kinds and kinds[-1] == EventKind.END
    written = recorder.stats.samples_written
    assert info.summary.n_samples == written and written >= 2000
    assert recorder.stats.samples_dropped == tick - written
    assert store.queries.find_gaps(session_id) == []


def test_stop_without_end_marks_the_session_aborted(store: SessionStore) -> None:
    session_id = store.create_session(None, {})
    samples_q: queue.Queue[Any] = queue.Queue()
    recorder = Recorder(store, session_id, samples_q, queue.Queue())
    recorder.start()
    for sample in sample_block(0, 700):
        samples_q.put(sample)
    recorder.request_stop()
    assert recorder.join(5.0)
    info = store.queries.get_session(session_id)
    assert info.status is SessionStatus.ABORTED and info.reason == STOPPED_WITHOUT_END
    assert info.summary.n_samples == 700


def test_a_refused_start_closes_its_row_refused_with_the_reason(store: SessionStore) -> None:
    session_id = store.create_session(None, {}, starting=True)
    assert store.queries.get_session(session_id).status is SessionStatus.STARTING
    recorder = Recorder(store, session_id, queue.Queue(), queue.Queue())
    recorder.start()  # a start claims its row before its loop runs
    recorder.refuse("start refused: the knee is outside the range of motion")
    assert recorder.join(5.0)
    info = store.queries.get_session(session_id)
    assert info.status is SessionStatus.REFUSED
    assert info.reason == "start refused: the knee is outside the range of motion"
    assert info.summary.n_samples == 0 and info.ended_at is not None
    assert recorder.final_status is SessionStatus.REFUSED


def test_a_session_has_one_recorder(store: SessionStore) -> None:
    session_id = store.create_session(None, {})
    first = Recorder(store, session_id, queue.Queue())
    first.start()
    with pytest.raises(StoreError, match="already has a recorder"):
        Recorder(store, session_id, queue.Queue()).start()
    with pytest.raises(StoreError, match="being recorded"):
        store.delete_session(session_id)
    first.request_stop()
    assert first.join(5.0)
    with pytest.raises(StoreError, match="is aborted, not starting or running"):
        Recorder(store, session_id, queue.Queue()).start()
