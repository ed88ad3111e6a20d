"""No fit outlives the identification service: shutdown waits for the running one.

A fit left running on its thread after its server had gone was inside a BLAS call when
the test process next forked (``pg_ctl``), and the fork hung for good: a fresh-clone
run stopped at 99 % of the non-browser tests.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from server.jobs.identification import IdentificationService
from sessions.store import SessionStore
from sessions.store_roles import StoreRoles


def _service(tmp_path: Path) -> tuple[SessionStore, IdentificationService]:
    store = SessionStore(tmp_path / "fits.sqlite3")
    return store, IdentificationService(StoreRoles.of_owner(store))


def test_shutdown_waits_for_the_running_fit_and_drops_the_queued_ones(tmp_path: Path) -> None:
    store, service = _service(tmp_path)
    started, ran = threading.Event(), []

    def slow_fit() -> None:
        started.set()
        time.sleep(0.5)
        ran.append("slow")

    try:
        service._pool.submit(service._run_then_release, 1, 0, slow_fit)
        service._pool.submit(service._run_then_release, 2, 0, lambda: ran.append("queued"))
        assert started.wait(10.0)
        began = time.monotonic()
        assert service.shutdown(timeout_s=10.0) is True
        assert ran == ["slow"]  # waited for; the queued one never ran
        assert time.monotonic() - began >= 0.3
    finally:
        store.close()


def test_a_fit_that_does_not_end_in_time_is_reported(tmp_path: Path) -> None:
    store, service = _service(tmp_path)
    release = threading.Event()
    try:
        service._pool.submit(service._run_then_release, 1, 0, lambda: release.wait(10.0))
        time.sleep(0.1)
        assert service.shutdown(timeout_s=0.2) is False
    finally:
        release.set()
        store.close()
