"""Helpers of the clinic tests: sessions recorded without a loop, waiting for a condition."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING, TypeVar

from control_core.contract import Event, EventKind
from sessions import SessionStore
from tests.support.synthetic import synthetic_block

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
