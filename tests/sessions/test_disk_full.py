"""A disk that fills up during a session: the session still ends with its real reason.

These run on a real 32 MiB tmpfs (:mod:`tests.support.disk`) filled to the last byte
while the recorder writes, so SQLite meets ENOSPC as on a full clinic disk (unlike
``PRAGMA max_page_count``, which never needs the WAL to grow).
"""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path
from typing import Any

from control_core.contract import Event, EventKind
from sessions import Recorder, SessionStore
from sessions.status import SessionStatus, StoreEventKind
from testbed.synthetic import sample_block
from tests.support.disk import fill, small_disk


def _record_until_full(store: SessionStore, disk: Path) -> tuple[int, Recorder]:
    session_id = store.create_session(None, {})
    samples: queue.Queue[Any] = queue.Queue()
    events: queue.Queue[Any] = queue.Queue()
    failed = threading.Event()
    recorder = Recorder(store, session_id, samples, events, on_error=lambda _: failed.set())
    recorder.start()
    events.put(Event(EventKind.START, 0, 0.0))
    for sample in sample_block(0, 2000):
        samples.put(sample)
    deadline = time.monotonic() + 10.0
    while recorder.stats.samples_written < 2000:
        assert time.monotonic() < deadline, "the recorder did not write the first samples"
        time.sleep(0.01)
    fill(disk)
    tick = 2000
    while not failed.is_set():  # the "loop" runs until it is told to stop
        assert tick < 2_000_000, "the recorder never met the full disk"
        for sample in sample_block(tick, 1000):
            samples.put(sample)
        tick += 1000
        time.sleep(0.002)
    events.put(Event(EventKind.END, tick - 1, (tick - 1) / 1000, "recorder failed", {"status": "faulted"}))
    assert recorder.join(10.0)
    return session_id, recorder


def test_a_full_disk_ends_the_session_with_its_reason_in_the_row(tmp_path: Path) -> None:
    with small_disk(tmp_path / "disk", size_mib=32) as disk:
        db = disk / "orthosis.sqlite3"
        with SessionStore(db) as store:
            assert store.reserve.held
            session_id, recorder = _record_until_full(store, disk)
            assert "full" in (recorder.error or ""), recorder.error
            assert recorder.final_status is SessionStatus.FAULTED
            info = store.queries.get_session(session_id)
            assert info.status is SessionStatus.FAULTED
            assert "database or disk is full" in info.reason
            kinds = [e.kind for e in store.queries.list_events(session_id)]
            assert StoreEventKind.RECORDER_ERROR in kinds and kinds[-1] == EventKind.END
            assert not store.reserve.held
            assert store.write_problem() is not None  # new sessions are refused
        # After a restart the row keeps its reason (it is not "aborted").
        with SessionStore(db) as again:
            assert again.mark_unfinished_aborted() == []
            assert again.queries.get_session(session_id).status is SessionStatus.FAULTED
            (disk / "filler").unlink()
            assert again.write_problem() is None
            assert again.reserve.held
