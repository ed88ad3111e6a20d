"""Faults on the way to the clinic database, on real parts: nothing lost, nothing twice, the status says why.

- the PostgreSQL server stopped (or killed with SIGKILL) in the middle of an upload, then started again;
- the device's server killed with SIGKILL in the middle of an upload, then started again;
- the clinic database's disk full (a small tmpfs under a tablespace; needs root to mount);
- the device's rights revoked, then granted again.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from sessions import SessionStore
from sessions.clinic.connection import connect
from sessions.clinic.schema import migrate_pg
from sessions.clinic.uploader import ClinicUploader
from testbed.postgres import USER, PgCluster
from tests.support.clinic import record_sessions, uploads_held_after_the_first, wait_for
from tests.support.servers import start_server, stop

N_SESSIONS = 12
N_SAMPLES = 300_000  # 5 minutes at 1 kHz: ~6.5 MB a session, so an upload lasts long enough to interrupt


@pytest.fixture(scope="module")
def recorded_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("faults") / "template.sqlite3"
    with SessionStore(path) as store:
        subject = store.create_subject("F-1", body_mass_kg=70.0, height_m=1.7)
        record_sessions(store, subject.id, N_SESSIONS, N_SAMPLES)
    return path


@pytest.fixture
def device_db(recorded_db: Path, tmp_path: Path) -> Path:
    path = tmp_path / "device.sqlite3"
    shutil.copy(recorded_db, path)
    return path


def clinic_sessions(url: str) -> int:
    with contextlib.suppress(Exception), connect(url) as pg:
        return int(pg.execute("SELECT COUNT(*) FROM sessions").fetchone()[0])
    return -1


def assert_clinic_matches(device: Path, url: str) -> None:
    """Every finished session of the device is in the clinic exactly once, with all its chunks and events."""
    with SessionStore(device) as store:
        local = {s.uuid: s for s in store.queries.list_sessions(limit=1000) if s.status != "running"}
        chunks = {s.uuid: len(store.queries.chunk_headers(s.id)) for s in local.values()}
        events = {s.uuid: len(store.queries.list_events(s.id)) for s in local.values()}
        assert store.queries.outbox_counts() == {}
    with connect(url) as pg:
        rows = pg.execute(
            "SELECT s.uuid::text, s.n_samples, (SELECT COUNT(*) FROM samples WHERE session_id = s.id),"
            " (SELECT COALESCE(SUM(n), 0) FROM samples WHERE session_id = s.id),"
            " (SELECT COUNT(*) FROM sample_overview WHERE session_id = s.id),"
            " (SELECT COUNT(*) FROM events WHERE session_id = s.id) FROM sessions AS s"
        ).fetchall()
    assert sorted(r[0] for r in rows) == sorted(local)  # no session missing, none twice
    for uuid, n_samples, n_chunks, n_in_chunks, n_overview, n_events in rows:
        assert n_samples == n_in_chunks == local[uuid].summary.n_samples
        assert n_chunks == n_overview == chunks[uuid] and n_events == events[uuid]


def kill_postgres(cluster: PgCluster) -> None:
    """SIGKILL to the postmaster and every backend: the server dies as in a crash."""
    pid = int((cluster.data / "postmaster.pid").read_text().split()[0])
    children = [p for p in os.listdir("/proc") if p.isdigit() and _parent(int(p)) == pid]
    for target in (pid, *map(int, children)):
        with contextlib.suppress(ProcessLookupError):
            os.kill(target, signal.SIGKILL)
    wait_for(lambda: not any(Path(f"/proc/{p}").exists() for p in (pid, *map(int, children))), what="its exit")


def _parent(pid: int) -> int:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return -1


@pytest.fixture
def uploader(device_db: Path, clinic_url: str) -> Iterator[ClinicUploader]:
    store = SessionStore(device_db)
    up = ClinicUploader(store, clinic_url, interval_s=0.2, max_backoff_s=1.0)
    yield up
    up.stop()
    store.close()


def pending(up: ClinicUploader) -> int:
    with up.store.reader() as reader:
        return sum(reader.outbox_counts().values())


@pytest.mark.parametrize("how", ["stop", "kill -9"])
def test_clinic_server_gone_mid_upload(
    how: str, uploader: ClinicUploader, pg_cluster: PgCluster, clinic_url: str, device_db: Path
) -> None:
    with uploads_held_after_the_first(clinic_url):
        uploader.start()
        wait_for(lambda: clinic_sessions(clinic_url) >= 1, what="the first upload")
        if how == "stop":
            pg_cluster.stop("fast")
        else:
            kill_postgres(pg_cluster)
        try:
            _offline_while_down(uploader)
        finally:
            pg_cluster.start()
    wait_for(lambda: pending(uploader) == 0 and uploader.status.state == "idle", timeout_s=120, what="the resume")
    assert (uploader.status.last_success_at or 0) > (uploader.status.last_error_at or 0)
    uploader.stop()
    assert_clinic_matches(device_db, clinic_url)


def _offline_while_down(uploader: ClinicUploader) -> None:
    """The uploader says it is offline, with sessions still queued, while the server is down."""
    wait_for(lambda: uploader.status.state == "offline", what="the offline state")
    assert uploader.status.last_error and pending(uploader) > 0
    time.sleep(1.5)  # rounds fail meanwhile
    assert uploader.status.state == "offline"


def test_device_server_killed_mid_upload(device_db: Path, clinic_url: str) -> None:
    with uploads_held_after_the_first(clinic_url):
        proc, url = start_server(device_db, "--clinic", clinic_url, new_session=True)
        try:
            wait_for(lambda: clinic_sessions(clinic_url) >= 1, what="the first upload")
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(30)
            done = clinic_sessions(clinic_url)
            assert done == 1, "the second upload was not held"
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    proc, url = start_server(device_db, "--clinic", clinic_url)
    try:
        status = wait_for(
            lambda: (s := httpx.get(url + "/api/clinic").json())["pending_total"] == 0 and s["state"] == "idle" and s,
            timeout_s=120,
            what="the upload after the restart",
        )
        assert status["uploaded"]["session"] <= N_SESSIONS - done + 1  # the interrupted one at most again
    finally:
        stop(proc)
    assert_clinic_matches(device_db, clinic_url)


def test_rights_revoked_then_granted(uploader: ClinicUploader, pg_cluster: PgCluster, clinic_url: str) -> None:
    with connect(clinic_url) as pg:
        migrate_pg(pg)
    dbname = clinic_url.rsplit("/", 1)[1]
    pg_cluster.admin(f"REVOKE INSERT ON sessions FROM {USER}", dbname)
    assert not uploader.run_round()
    assert uploader.status.state == "error" and "permission denied" in (uploader.status.last_error or "")
    with uploader.store.reader() as reader:
        problems = reader.outbox_problems()
        assert reader.outbox_counts() == {"session": N_SESSIONS}
        status = uploader.describe(reader)
    assert status["problems_total"] == N_SESSIONS  # every blocked session is counted, not only those shown
    assert len(problems) == 5  # the five most tried
    assert all(p["attempts"] == 1 and "permission denied" in p["error"] for p in problems)
    assert clinic_sessions(clinic_url) == 0
    pg_cluster.admin(f"GRANT INSERT ON sessions TO {USER}", dbname)
    assert uploader.run_round(), uploader.status.last_error
    assert uploader.status.state == "idle"
    with uploader.store.reader() as reader:
        status = uploader.describe(reader)
    # Recovered: nothing stale is shown.
    assert status["last_error"] is None and status["problems"] == [] and status["problems_total"] == 0
    assert status["last_error_at"] is not None  # when the last one was stays known
    assert_clinic_matches(uploader.store.path, clinic_url)


@contextlib.contextmanager
def small_disk(cluster: PgCluster, size_mb: int) -> Iterator[Path]:
    """A tmpfs of ``size_mb`` owned by the cluster's user (root only), unmounted at the end."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs for the full-disk test needs root")
    folder = Path(tempfile.mkdtemp(prefix="orthosis-pg-disk-"))
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(folder)], check=False)
    if mounted.returncode != 0:
        folder.rmdir()
        pytest.skip("this machine does not allow mounting a tmpfs (no CAP_SYS_ADMIN)")
    try:
        if cluster.user is not None:
            shutil.chown(folder, cluster.user, cluster.user if cluster.user == "postgres" else None)
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=False)
        folder.rmdir()


def test_clinic_disk_full(uploader: ClinicUploader, pg_cluster: PgCluster, clinic_url: str) -> None:
    with connect(clinic_url) as pg:
        migrate_pg(pg)
    dbname = clinic_url.rsplit("/", 1)[1]
    with small_disk(pg_cluster, 16) as folder:
        pg_cluster.admin(f"CREATE TABLESPACE small_{dbname} LOCATION '{folder}'")
        try:
            pg_cluster.admin(f"ALTER TABLE samples SET TABLESPACE small_{dbname}", dbname)
            assert not uploader.run_round()
            assert uploader.status.state == "error"
            assert "No space left on device" in (uploader.status.last_error or "")
            stored = clinic_sessions(clinic_url)
            assert 0 < stored < N_SESSIONS and pending(uploader) == N_SESSIONS - stored
            pg_cluster.admin("ALTER TABLE samples SET TABLESPACE pg_default", dbname)  # room again
            assert uploader.run_round(), uploader.status.last_error
        finally:
            pg_cluster.admin("ALTER TABLE samples SET TABLESPACE pg_default", dbname)
            pg_cluster.admin(f"DROP TABLESPACE small_{dbname}")
    assert_clinic_matches(uploader.store.path, clinic_url)
