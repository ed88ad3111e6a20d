"""The background uploader of a device's server: empties the outbox into the clinic database.

It runs in a thread of the server process (never in the control loop's process) and
never holds the store's writer lock for longer than one outbox update. Each round:

1. connect (once; the clinic schema is migrated on connect) and record the device;
2. measure the clinic database's clock against this device's (edits of shared records
   are stamped in the clinic's time: :mod:`sessions.storage.edit_clock`);
3. send every replicated kind in :data:`~sessions.clinic.replication.REPLICATED` order
   (patients' edits, the device profile, finished sessions), item by item; an item
   leaves the outbox only after the clinic committed it;
4. pull the shared records changed in the clinic (patients, protocols, session notes)
   into the local copy.

A lost connection ends the round: the state becomes ``offline`` with the reason, and
the next round (after a back-off of 1 s doubling up to ``max_backoff_s``) reconnects
and resumes where the outbox stands. An item refused by the clinic (permission, full
disk...) stays in the outbox with its reason and attempt count: ``error``. Nothing is
sent twice, because every item is de-duplicated by its uuid in the clinic, and nothing
is dropped, because the outbox row outlives any crash until the commit is known.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from dataclasses import dataclass, field
from datetime import timedelta
from typing import Any

from sessions.clinic.connection import ClinicUnavailableError, connect, describe, failure_text
from sessions.clinic.replication import PULLED, REPLICATED, SUBJECTS, Replicated
from sessions.clinic.schema import migrate_pg
from sessions.clinic.upload import register_device
from sessions.reader import SessionReader
from sessions.storage.checks import installed_version
from sessions.storage.connection import connect_reader
from sessions.storage.lww import LwwTable, pull_changes
from sessions.store import SessionStore

log = logging.getLogger("orthosis.clinic")

CLOCK_WARNING = timedelta(seconds=60)
"""A clock this far off the clinic's is logged (edits are stamped in the clinic's time anyway)."""


def _connection_lost(exc: BaseException) -> bool:
    """True for a failure of the link or of the server itself (SQLSTATE class 08, 57P), not of an item."""
    sqlstate = getattr(exc, "sqlstate", None)
    return sqlstate is None or sqlstate.startswith(("08", "57P"))


@dataclass
class UploaderStatus:
    """What the uploader did last (read by ``/api/clinic``)."""

    state: str = "starting"
    """``starting``, ``idle`` (nothing pending), ``uploading``, ``offline`` or ``error``."""
    uploaded: dict[str, int] = field(default_factory=dict)
    last_success_at: float | None = None
    last_error: str | None = None
    last_error_at: float | None = None
    clock_offset_s: float | None = None
    """The clinic database's clock minus this device's, at the last contact."""
    deferred_subjects: int = 0
    """Pulled patients left aside because their code is taken here (a conflict to resolve)."""
    deferred: dict[str, int] = field(default_factory=dict)
    """Pulled records left aside, by table (patients as above; protocols whose patient is not here)."""


class ClinicUploader:
    """Uploads the store's outbox to the clinic database in a thread of its own.

    Args:
        store: The device's store (its writer removes sent items).
        conninfo: libpq connection string of the clinic database.
        interval_s: Pause between rounds when everything was sent.
        max_backoff_s: Longest pause after a failed round.
    """

    def __init__(
        self, store: SessionStore, conninfo: str, *, interval_s: float = 1.0, max_backoff_s: float = 10.0
    ) -> None:
        self.store = store
        self.conninfo = conninfo
        self.target = describe(conninfo)
        self.interval_s = interval_s
        self.max_backoff_s = max_backoff_s
        self.status = UploaderStatus()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name="clinic-uploader", daemon=True)
        self._pg: Any = None
        self._lock = threading.Lock()

    # -- lifecycle -------------------------------------------------------------------

    def start(self) -> None:
        """Start the thread."""
        self._thread.start()

    def stop(self, timeout_s: float = 10.0) -> None:
        """Ask the thread to end after the item in progress, and wait for it."""
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        self._close()

    def wake(self) -> None:
        """Start the next round now (e.g. a session just finished)."""
        self._wake.set()

    def _close(self) -> None:
        if self._pg is not None:
            with contextlib.suppress(Exception):  # the connection is being dropped anyway
                self._pg.close()
            self._pg = None

    def _run(self) -> None:
        backoff_s = 1.0
        while not self._stop.is_set():
            try:
                ok = self.run_round()
            except Exception as exc:  # a local failure (the device's disk...): keep the thread, say why
                log.exception("clinic upload round failed")
                self._failed("error", exc)
                ok = False
            pause = self.interval_s if ok else backoff_s
            backoff_s = 1.0 if ok else min(backoff_s * 2, self.max_backoff_s)
            self._wake.wait(pause)
            self._wake.clear()

    # -- one round -------------------------------------------------------------------

    def run_round(self) -> bool:
        """Send what is pending and pull patients; True when nothing failed."""
        import psycopg

        with self._lock:
            local = connect_reader(self.store.path)
            try:
                self._connect()
                self._measure_clock()
                failures = sum(self._send_kind(local, kind) for kind in REPLICATED)
                self._pull()
            except (psycopg.Error, ClinicUnavailableError) as exc:
                lost = isinstance(exc, ClinicUnavailableError) or _connection_lost(exc)
                self._close()
                self._failed("offline" if lost else "error", exc)
                return False
            finally:
                local.close()
        if failures:
            self.status.state = "error"
            return False
        self.status.state = "idle"
        self.status.last_success_at = time.time()
        self.status.last_error = None  # recovered: the reason is no longer true (its time stays)
        return True

    def _connect(self) -> None:
        if self._pg is not None and not self._pg.closed:
            return
        self._pg = connect(self.conninfo, autocommit=True)
        applied = migrate_pg(self._pg)
        if applied:
            log.info("clinic database %s migrated to %s", self.target, applied[-1])
        with self._pg.transaction():
            register_device(self._pg, self.store.device_id, installed_version())
        log.info("connected to the clinic database %s", self.target)

    def _measure_clock(self) -> None:
        """Measure the clinic's clock minus this device's (half the round trip is the uncertainty)."""
        before = self.store.clock()
        clinic_now = self._pg.execute("SELECT clock_timestamp()").fetchone()[0]
        after = self.store.clock()
        offset = clinic_now - (before + (after - before) / 2)
        if abs(offset) > CLOCK_WARNING and abs(offset.total_seconds() - (self.status.clock_offset_s or 0.0)) > 1.0:
            log.warning(
                "this device's clock is %.1f s off the clinic database's: edits are stamped in the clinic's time",
                -offset.total_seconds(),
            )
        self.status.clock_offset_s = offset.total_seconds()
        self.store.set_clock_offset(offset)

    def _send_kind(self, local: Any, kind: Replicated) -> int:
        """Send every pending item of one kind; the number that failed."""
        import psycopg

        refs = [r[0] for r in local.execute("SELECT ref FROM outbox WHERE kind = ? ORDER BY id", (kind.kind,))]
        failed = 0
        for start in range(0, len(refs), kind.batch):
            if self._stop.is_set():
                break
            batch = refs[start : start + kind.batch]
            self.status.state = "uploading"
            try:
                kind.send(self._pg, local, self.store.device_id, batch)
            except psycopg.Error as exc:
                if self._pg.broken or _connection_lost(exc):
                    raise
                self._item_failed(kind, batch, exc)
                failed += len(batch)
                continue
            except (ClinicUnavailableError, LookupError) as exc:
                self._item_failed(kind, batch, exc)
                failed += len(batch)
                continue
            self.store.outbox_done(kind.kind, batch)
            self.status.uploaded[kind.kind] = self.status.uploaded.get(kind.kind, 0) + len(batch)
        return failed

    def _item_failed(self, kind: Replicated, batch: list[str], exc: BaseException) -> None:
        """The clinic refused items (permission, full disk...): they stay queued with the reason."""
        text = failure_text(exc, self.conninfo)
        for ref in batch:
            self.store.outbox_failed(kind.kind, ref, text)
        self._failed("error", exc)

    def _pull(self) -> None:
        for spec in PULLED:
            self.status.deferred[spec.table] = self._pull_table(spec)
        self.status.deferred_subjects = self.status.deferred.get(SUBJECTS.table, 0)

    def _pull_table(self, spec: LwwTable) -> int:
        """Pull one shared table's changes page by page; the number of records deferred."""
        deferred = 0
        while not self._stop.is_set():
            after = self.store.pull_cursor(spec)
            records = pull_changes(self._pg, spec, after)
            self._pg.rollback()  # end the read transaction
            if not records:
                return 0
            deferred = self.store.apply_clinic_records(spec, records)
            if deferred or len(records) < 500:
                return deferred
        return deferred

    def _failed(self, state: str, exc: BaseException) -> None:
        text = failure_text(exc, self.conninfo)
        if self.status.last_error != text:
            log.warning("clinic upload to %s: %s", self.target, text)
        self.status.state = state
        self.status.last_error = text
        self.status.last_error_at = time.time()

    # -- status ----------------------------------------------------------------------

    def describe(self, reader: SessionReader) -> dict[str, Any]:
        """The status for ``/api/clinic``: state, pending items, the last error (no credentials)."""
        pending = reader.outbox_counts()
        status = self.status
        return {
            "configured": True,
            "mode": "device",
            "target": self.target,
            "device_id": self.store.device_id,
            "state": status.state if status.state != "idle" or not pending else "uploading",
            "pending": {kind.kind: pending.get(kind.kind, 0) for kind in REPLICATED},
            "pending_total": sum(pending.values()),
            "uploaded": dict(status.uploaded),
            "last_success_at": status.last_success_at,
            "last_error": status.last_error,
            "last_error_at": status.last_error_at,
            "clock_offset_s": status.clock_offset_s,
            "deferred_subjects": status.deferred_subjects,
            "deferred": dict(status.deferred),
            "problems": reader.outbox_problems(),
            "problems_total": reader.outbox_problem_count(),
        }
