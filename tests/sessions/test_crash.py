"""A child process recording at real-time pace is killed with SIGKILL.

The next start must find an intact file, mark the session aborted, and have every
sample up to at most 0.5 s before the kill.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from control_core.contract import EventKind
from sessions import SessionStore
from sessions.status import SessionStatus
from tests.support import REPO_ROOT

ROOT = REPO_ROOT

CHILD = textwrap.dedent(
    """
    import queue, sys, time
    from control_core.contract import Event, EventKind
    from sessions import Recorder, SessionStore
    from testbed.synthetic import sample_block

    store = SessionStore(sys.argv[1])
    session_id = store.create_session(None, {"controller": "PID"}, controller="PID")
    samples_q = queue.Queue(maxsize=10_000)
    events_q = queue.Queue()
    recorder = Recorder(store, session_id, samples_q, events_q)
    recorder.start()
    events_q.put(Event(EventKind.START, 0, 0.0, "start"))
    samples = sample_block(0, 60_000)
    print("session", session_id, flush=True)
    began = time.perf_counter()
    for sample in samples:
        while time.perf_counter() - began < sample[1]:
            time.sleep(0.0005)
        samples_q.put_nowait(sample)
        if sample[0] % 20 == 0:
            print("tick", sample[0], repr(sample[1]), flush=True)
    """
)


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_mid_session_loses_at_most_half_a_second(tmp_path: Path) -> None:
    db = tmp_path / "orthosis.sqlite3"
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    child = subprocess.Popen(
        [sys.executable, str(script), str(db)], cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True
    )
    assert child.stdout is not None
    reached_s = -1.0
    session_id = None
    deadline = time.monotonic() + 30.0
    try:
        for line in child.stdout:
            words = line.split()
            if words[0] == "session":
                session_id = int(words[1])
            elif words[0] == "tick":
                reached_s = float(words[2])
                if reached_s >= 1.7:
                    break  # the child has just put the sample of t = reached_s
            assert time.monotonic() < deadline, "child too slow"
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(10.0)
    assert child.returncode == -signal.SIGKILL
    assert session_id is not None and reached_s >= 1.7
    # Lines the child wrote before it died but we had not read yet: its real progress
    # (to within the 20 ticks between reports), even if this process lagged behind.
    for line in child.stdout.read().splitlines(keepends=True):
        words = line.split()
        if line.endswith("\n") and len(words) == 3 and words[0] == "tick":
            reached_s = float(words[2])

    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"

    with SessionStore(db) as store:
        assert store.queries.get_session(session_id).status is SessionStatus.RUNNING
        assert store.mark_unfinished_aborted() == [session_id]
        info = store.queries.get_session(session_id)
        assert info.status is SessionStatus.ABORTED
        window = store.queries.get_samples_window(session_id, 0.0, 100.0)
        events = store.queries.list_events(session_id)
        gaps = store.queries.find_gaps(session_id)

    n = len(window)
    np.testing.assert_array_equal(window["tick"], np.arange(n))  # contiguous from 0
    assert gaps == []
    last_s = float(window["t_s"][-1])
    assert reached_s - 0.5 <= last_s <= reached_s + 0.05, (last_s, reached_s)
    assert info.summary.n_samples == n
    assert info.duration_s == pytest.approx(last_s + 0.001)
    assert [e.kind for e in events] == [EventKind.START]
