"""Helpers of the clinic tests: sessions recorded without a loop, waiting for a condition."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING, TypeVar

from control_core.contract import Event, EventKind
from sessions import SessionStore
from sessions.clinic.schema import migrate_pg
from testbed.synthetic import synthetic_block

if TYPE_CHECKING:
    from sessions.clinic.uploader import ClinicUploader

T = TypeVar("T")


def record_sessions(
    store: SessionStore, subject_id: int | None, count: int, n_samples: int, *, start: datetime | None = None
) -> list[str]:
    """Record ``count`` finished sessions of synthetic samples; their uuids."""
    start = start or datetime(2026, 3, 1, 9, 0, tzinfo=UTC)
    uuids = []
    for i in range(count):
        began = start + timedelta(hours=i)
        session_id = store.create_session(subject_id, {"index": i}, controller="APSMC", started_at=began)
        store.append_samples(session_id, synthetic_block(0, n_samples))  # type: ignore[arg-type]
        store.append_events(session_id, [Event(EventKind.START, 0, 0.0, "start")])
        store.finish_session(session_id, "completed", "done", ended_at=began + timedelta(seconds=n_samples / 1000))
        uuids.append(str(store.queries.get_session(session_id).uuid))
    return uuids


@dataclass
class Device:
    """A device's store and its uploader, synchronised by hand (one round at a time)."""

    store: SessionStore
    uploader: ClinicUploader

    def sync(self) -> None:
        assert self.uploader.run_round(), self.uploader.status.last_error

    def subject(self, code: str) -> dict[str, object]:
        return self.store.queries.get_subject_by_code(code).to_dict()


def wait_for(check: Callable[[], T | None], timeout_s: float = 30.0, what: str = "the condition") -> T:
    """Poll ``check`` until it returns something truthy; that value."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = check()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} did not happen within {timeout_s} s")
        time.sleep(0.05)


UPLOAD_GATE_LOCK = 4242
"""The advisory lock :func:`uploads_held_after_the_first` holds."""


@contextmanager
def uploads_held_after_the_first(url: str) -> Iterator[None]:
    """Let one session into the clinic database, then hold every later one mid-insert.

    A trigger on the clinic's ``sessions`` makes each insert after the first wait for an
    advisory lock this context holds: an outage or a kill "mid-upload" then happens with
    one session stored and the rest still queued, whatever the machine's speed. The
    waiting insert is part of the uploader's transaction, so it is lost with it (a kill of
    either side), as an insert in flight would be. Leaving releases the lock (on a
    connection that is still alive) and drops the trigger.
    """
    import psycopg

    with psycopg.connect(url, autocommit=True) as conn:
        migrate_pg(conn)
        conn.execute(
            f"""CREATE OR REPLACE FUNCTION test_hold_uploads() RETURNS trigger AS $$
                BEGIN
                  IF (SELECT count(*) FROM sessions) >= 1 THEN
                    PERFORM pg_advisory_xact_lock({UPLOAD_GATE_LOCK});
                  END IF;
                  RETURN NEW;
                END $$ LANGUAGE plpgsql"""
        )
        conn.execute("DROP TRIGGER IF EXISTS test_hold_uploads ON sessions")
        conn.execute(
            "CREATE TRIGGER test_hold_uploads BEFORE INSERT ON sessions"
            " FOR EACH ROW EXECUTE FUNCTION test_hold_uploads()"
        )
    holder = psycopg.connect(url, autocommit=True)
    holder.execute("SELECT pg_advisory_lock(%s)", (UPLOAD_GATE_LOCK,))
    try:
        yield
    finally:
        with contextlib.suppress(psycopg.Error):
            holder.close()
        wait_for(lambda: _drop_gate(url), timeout_s=60, what="the clinic database back to drop the upload gate")


def _drop_gate(url: str) -> bool:
    import psycopg

    try:
        with psycopg.connect(url, autocommit=True, connect_timeout=2) as conn:
            conn.execute("DROP TRIGGER IF EXISTS test_hold_uploads ON sessions")
            conn.execute("DROP FUNCTION IF EXISTS test_hold_uploads()")
    except psycopg.OperationalError:
        return False
    return True
