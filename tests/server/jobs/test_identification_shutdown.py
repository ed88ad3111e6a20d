"""No fit outlives the identification service: shutdown stops the running one and waits for it.

A fit left running on its thread after its server had gone was inside a BLAS call when
the test process next forked (``pg_ctl``), and the fork hung for good: a fresh-clone
run stopped at 99 % of the non-browser tests.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from server.jobs.identification import STOPPED_REASON, IdentificationService
from server.schemas.pendulum import TrackingIdentifyBody
from sessions.plant_models import IdentificationStatus
from sessions.store import SessionStore
from sessions.store_roles import StoreRoles
from testbed.synthetic import synthetic_block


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


def test_shutdown_stops_a_long_running_fit_and_records_why(tmp_path: Path) -> None:
    # A fit of a two-minute tracking session took 90 s; shutdown waited its 60 s, gave up,
    # and the fit held the process's exit for the rest (a test module's run took 2 min 20 s).
    store, service = _service(tmp_path)
    try:
        subject = store.create_subject("LONG1", body_mass_kg=70.0, height_m=1.75)
        config = {"kind": "tracking"}
        sid = store.create_session(subject.id, config, trajectory_kind="sine", backend="sim", period_s=0.001)
        for start in range(0, 120_000, 20_000):
            store.append_samples(sid, [tuple(row) for row in synthetic_block(start, 20_000).tolist()])
        store.finish_session(sid, "completed", "exercise completed")
        run = service.start_tracking(sid, TrackingIdentifyBody(actuator_delay_ticks=0))
        deadline = time.monotonic() + 30.0
        while service._running == 0:  # the fit has begun (its samples read)
            assert time.monotonic() < deadline
            time.sleep(0.05)
        time.sleep(1.0)
        # Stopped at its next simulation (0.1-0.5 s on a quiet machine, a few seconds beside
        # CPU-bound programs); not asked to, it runs on for a minute or more.
        assert service.shutdown(timeout_s=30.0) is True
        record = store.queries.get_identification(run.id)
        assert (record.status, record.reason) == (IdentificationStatus.FAILED, STOPPED_REASON)
    finally:
        store.close()
