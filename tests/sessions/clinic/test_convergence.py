"""Convergence as a property: any interleaving of offline edits, creations, conflicts and resolutions
on two devices and the station ends, once everyone has synced, with every copy of every patient equal
and every acknowledged edit in the clinic's history (a real PostgreSQL; hypothesis drives the steps).

A device is offline when its uploader cannot reach the database (its address is a closed
port on loopback: a real connection refusal), restarts (its store closed and opened again,
a new uploader), and has its clock set minutes off. The station edits patients and resolves
conflicts. At the end every device comes back, the remaining conflicts are resolved, and
everyone syncs until nothing is left to send.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import sqlite3
import tempfile
from concurrent.futures import ThreadPoolExecutor
from datetime import timedelta
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, precondition, rule, run_state_machine_as_test

from sessions import SessionStore
from sessions.clinic.connection import connect
from sessions.clinic.reader import ClinicReader
from sessions.clinic.station import StationStore, clinic_conflicts, resolve_clinic_conflict
from sessions.clinic.uploader import ClinicUploader
from sessions.errors import DuplicateSubjectError, NotFoundError
from testbed.clinic_sync import SkewedClock, divergent_fields, patient_copy
from testbed.postgres import PgCluster

CODES = ("P1", "P2", "p2", "P3")
FIELDS = {
    "body_mass_kg": st.sampled_from([50.0, 60.5, 90.0]),
    "height_m": st.sampled_from([1.5, 1.75, 1.9]),
    "notes": st.sampled_from(["", "from a", "from b", "4,5 kg lighter"]),
}


def closed_port_url(url: str) -> str:
    """The same database at a loopback port nobody listens on (connections are refused)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    head, _, tail = url.partition("@")
    _, _, rest = tail.partition("/")
    return f"{head}@127.0.0.1:{port}/{rest}"


class Node:
    """One device: its store, its uploader, its clock, online or not."""

    def __init__(self, path: Path, url: str) -> None:
        self.path, self.url, self.clock, self.online = path, url, SkewedClock(), True
        self.store = SessionStore(path, clock=self.clock)
        self.uploader = ClinicUploader(self.store, url)

    def sync(self) -> bool:
        self.uploader.conninfo = self.url if self.online else closed_port_url(self.url)
        return self.uploader.run_round()

    def restart(self) -> None:
        self.uploader.stop(1.0)
        self.store.close()
        self.store = SessionStore(self.path, clock=self.clock)
        self.uploader = ClinicUploader(self.store, self.url)

    def close(self) -> None:
        self.uploader.stop(1.0)
        self.store.close()

    def edit_uuids(self) -> set[str]:
        conn = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True)
        try:
            return {r[0] for r in conn.execute("SELECT edit_uuid FROM subject_edits")}
        finally:
            conn.close()


class ClinicMachine(RuleBasedStateMachine):
    cluster: PgCluster

    def __init__(self) -> None:
        super().__init__()
        self.dir = Path(tempfile.mkdtemp(prefix="convergence-"))
        self.url = self.cluster.url(self.cluster.new_database())
        self.nodes = [Node(self.dir / name / "orthosis.sqlite3", self.url) for name in ("a", "b")]
        self.station = StationStore(self.url)
        self.station_edits = 0

    # -- devices ---------------------------------------------------------------------

    @rule(n=st.integers(0, 1), code=st.sampled_from(CODES), mass=FIELDS["body_mass_kg"])
    def create(self, n: int, code: str, mass: float) -> None:
        with contextlib.suppress(DuplicateSubjectError):  # taken here: refused on the spot, nothing acknowledged
            self.nodes[n].store.create_subject(code, body_mass_kg=mass, height_m=1.7)

    @rule(n=st.integers(0, 1), pick=st.integers(0, 5), data=st.data())
    def edit(self, n: int, pick: int, data: st.DataObject) -> None:
        subjects = self.nodes[n].store.queries.list_subjects()
        if not subjects:
            return
        field = data.draw(st.sampled_from(sorted(FIELDS)))
        value: Any = data.draw(FIELDS[field])
        self.nodes[n].store.update_subject(subjects[pick % len(subjects)].id, **{field: value})

    @rule(n=st.integers(0, 1), pick=st.integers(0, 5), code=st.sampled_from(CODES))
    def recode(self, n: int, pick: int, code: str) -> None:
        subjects = self.nodes[n].store.queries.list_subjects()
        if subjects:
            with contextlib.suppress(DuplicateSubjectError):
                self.nodes[n].store.update_subject(subjects[pick % len(subjects)].id, code=code)

    @rule(n=st.integers(0, 1))
    def sync(self, n: int) -> None:
        self.nodes[n].sync()

    @rule()
    def sync_both_at_once(self) -> None:
        """Both devices' rounds at the same time (as their servers' uploaders run): none may fail."""
        with ThreadPoolExecutor(2) as pool:
            done = list(pool.map(lambda node: node.sync(), self.nodes))
        for node, ok in zip(self.nodes, done, strict=True):
            assert ok or not node.online, node.uploader.status.last_error

    @rule(n=st.integers(0, 1))
    def toggle_link(self, n: int) -> None:
        self.nodes[n].online = not self.nodes[n].online

    @rule(n=st.integers(0, 1))
    def restart(self, n: int) -> None:
        self.nodes[n].restart()

    @rule(n=st.integers(0, 1), minutes=st.sampled_from([-10, -1, 1, 10]))
    def set_clock(self, n: int, minutes: int) -> None:
        self.nodes[n].clock.skew += timedelta(minutes=minutes)

    # -- the station -----------------------------------------------------------------

    @rule(pick=st.integers(0, 5), data=st.data())
    def station_edit(self, pick: int, data: st.DataObject) -> None:
        subjects = self.station.queries.list_subjects()
        if not subjects:
            return
        field = data.draw(st.sampled_from(sorted(FIELDS)))
        self.station.update_subject(subjects[pick % len(subjects)].id, **{field: data.draw(FIELDS[field])})
        self.station_edits += 1

    @precondition(lambda self: bool(clinic_conflicts(self.url)))
    @rule(pick=st.integers(0, 5), merge=st.booleans(), code=st.sampled_from(["R1", "R2"]))
    def resolve(self, pick: int, merge: bool, code: str) -> None:
        conflicts = clinic_conflicts(self.url)
        chosen = conflicts[pick % len(conflicts)]["uuid"]
        with contextlib.suppress(DuplicateSubjectError, NotFoundError):
            resolve_clinic_conflict(self.url, chosen, "merge" if merge else "rename", None if merge else code)

    # -- the end -----------------------------------------------------------------------

    def settle(self) -> None:
        """Everyone back online, conflicts merged, rounds until nothing is pending."""
        for node in self.nodes:
            node.online = True
        for _ in range(8):
            for node in self.nodes * 2:
                assert node.sync(), node.uploader.status.last_error
            conflicts = clinic_conflicts(self.url)
            for conflict in conflicts:
                resolve_clinic_conflict(self.url, conflict["uuid"], "merge", None)
            pending = [n.store.queries.outbox_counts() for n in self.nodes]
            if not conflicts and not any(pending):
                break
        for node in self.nodes:
            assert node.sync(), node.uploader.status.last_error

    def teardown(self) -> None:
        try:
            self.settle()
            with ClinicReader(self.url) as clinic:
                in_clinic = patient_copy(clinic)
            copies = [patient_copy(node.store.queries) for node in self.nodes]
            assert divergent_fields(copies, in_clinic) == []
            assert all(copy == in_clinic for copy in copies)
            with connect(self.url) as pg:
                history = {r[0] for r in pg.execute("SELECT edit_uuid::text FROM subject_history")}
                by_station = pg.execute("SELECT count(*) FROM subject_history WHERE device_id = 'station'").fetchone()
            for node in self.nodes:
                assert node.edit_uuids() <= history  # every edit a device acknowledged is in the clinic
            assert by_station[0] >= self.station_edits
        finally:
            for node in self.nodes:
                node.close()
            self.station.close()
            shutil.rmtree(self.dir, ignore_errors=True)


def test_every_copy_converges(pg_cluster: PgCluster) -> None:
    ClinicMachine.cluster = pg_cluster
    run_state_machine_as_test(
        ClinicMachine,
        settings=settings(
            max_examples=int(os.environ.get("CONVERGENCE_EXAMPLES", "12")),
            stateful_step_count=30,
            deadline=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
        ),
    )
