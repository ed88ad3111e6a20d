"""One suite of history queries, run against both stores: the device's SQLite and the clinic's PostgreSQL.

The same recorded sessions are read from a real SQLite file and, after a real upload,
from a real PostgreSQL server; every query must give the recorded values on both.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from control_core.contract import Event, EventKind
from sessions import NotFoundError, SessionStore
from sessions.clinic.reader import ClinicReader
from sessions.clinic.uploader import ClinicUploader
from sessions.history import HistoryQueries
from sessions.storage.layout import samples_to_block
from testbed.postgres import PgCluster
from testbed.synthetic import sample_block

LONG_N = 40_000  # past RAW_DECIMATION_MAX_SAMPLES: plots come from the overview
SHORT_N = 3_000


@dataclass
class Recorded:
    """What was recorded, by name: local ids and uuids, the samples."""

    store: SessionStore
    uuids: dict[str, str]
    samples: dict[str, np.ndarray]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Recorded]:
    store = SessionStore(tmp_path_factory.mktemp("history") / "device.sqlite3")
    a = store.create_subject("P-A", body_mass_kg=70.0, height_m=1.7)
    b = store.create_subject("p-b", body_mass_kg=60.0)
    plan = [
        ("long", a.id, "APSMC", LONG_N, "2026-01-02T10:00:00+00:00", "completed"),
        ("short", a.id, "PID", SHORT_N, "2026-01-03T10:00:00+00:00", "stopped"),
        ("other", b.id, "APSMC", SHORT_N, "2026-01-01T09:00:00+00:00", "faulted"),
    ]
    uuids, samples = {}, {}
    for name, subject_id, controller, n, started, status in plan:
        session_id = store.create_session(subject_id, {"name": name}, controller=controller, started_at=started)
        rows = sample_block(0, n)
        store.append_samples(session_id, rows)
        store.append_events(session_id, [Event(EventKind.START, 0, 0.0, "go"), Event(EventKind.END, n - 1, 1.0, name)])
        store.finish_session(session_id, status, name, ended_at=started.replace("10:", "11:", 1))
        uuids[name] = str(store.queries.get_session(session_id).uuid)
        samples[name] = samples_to_block(rows)
    store.create_session(a.id, {"name": "live"}, controller="PID", started_at="2026-01-04T10:00:00+00:00")
    yield Recorded(store, uuids, samples)
    store.close()


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def history(request: pytest.FixtureRequest, recorded: Recorded) -> Iterator[HistoryQueries]:
    if request.param == "sqlite":
        with recorded.store.reader() as reader:
            yield reader
        return
    cluster: PgCluster = request.getfixturevalue("pg_cluster")
    url = cluster.url(cluster.new_database())
    uploader = ClinicUploader(recorded.store, url)
    assert uploader.run_round(), uploader.status.last_error
    with ClinicReader(url) as reader:
        yield reader


def ids(history: HistoryQueries) -> dict[str, int]:
    """The backend's session ids by the names of :func:`recorded`."""
    return {s.config["name"]: s.id for s in history.list_sessions(limit=1000)}


def test_list_is_newest_first_and_filters(history: HistoryQueries, recorded: Recorded) -> None:
    sessions = history.list_sessions()
    names = [s.config["name"] for s in sessions]
    # The live session stays on the device: only finished sessions are sent to the clinic.
    expected = ["short", "long", "other"]
    assert names == (["live", *expected] if isinstance(history, type(recorded.store.queries)) else expected)
    assert {s.uuid for s in sessions} >= set(recorded.uuids.values())
    assert {s.device_id for s in sessions} == {recorded.store.device_id}
    a = history.get_subject_by_code("p-a")
    assert [s.config["name"] for s in history.list_sessions(subject_id=a.id, status="completed")] == ["long"]
    assert history.count_sessions(controller="APSMC") == 2
    assert history.count_sessions(since="2026-01-02T00:00:00+00:00", until="2026-01-03T00:00:00+00:00") == 1
    assert history.count_sessions(device_id=recorded.store.device_id) == len(sessions)
    assert history.count_sessions(device_id="00000000-0000-0000-0000-000000000000") == 0
    assert [s.config["name"] for s in history.list_sessions(limit=1, offset=1)] == [names[1]]


def test_detail_summary_and_events(history: HistoryQueries, recorded: Recorded) -> None:
    local = recorded.store.queries.get_session(recorded.store.queries.list_sessions(controller="PID")[-1].id)
    session = history.get_session(ids(history)["short"])
    assert session.uuid == local.uuid == recorded.uuids["short"]
    assert session.subject_code == "P-A"
    assert session.status == "stopped" and session.reason == "short"
    assert session.summary == local.summary and session.summary.n_samples == SHORT_N
    assert session.started_at == local.started_at and session.ended_at == local.ended_at
    events = history.list_events(session.id)
    assert [(e.kind, e.tick, e.reason) for e in events] == [
        (EventKind.START, 0, "go"),
        (EventKind.END, SHORT_N - 1, "short"),
    ]
    with pytest.raises(NotFoundError):
        history.get_session(10**9)


def test_subjects(history: HistoryQueries) -> None:
    subjects = history.list_subjects()
    assert [s.code for s in subjects] == ["P-A", "p-b"]
    assert subjects[0].body_mass_kg == 70.0 and subjects[0].height_m == 1.7
    assert history.get_subject(subjects[1].id).uuid == subjects[1].uuid
    with pytest.raises(NotFoundError):
        history.get_subject_by_code("nobody")


def test_full_resolution_window_is_exact(history: HistoryQueries, recorded: Recorded) -> None:
    block = recorded.samples["long"]
    window = history.get_samples_window(ids(history)["long"], 10.0, 12.5)
    expected = block[(block[:, 1] >= 10.0) & (block[:, 1] <= 12.5)]
    np.testing.assert_array_equal(window["tick"], expected[:, 0].astype(np.int64))
    np.testing.assert_array_equal(window["t_s"], expected[:, 1])
    np.testing.assert_array_equal(window["q_rad"], expected[:, 3].astype(np.float32).astype(np.float64))


def test_decimated_plot_keeps_extremes(history: HistoryQueries, recorded: Recorded) -> None:
    block = recorded.samples["long"]
    plot = history.get_samples_decimated(ids(history)["long"], points=2000)
    assert plot.decimated and plot.source_samples == LONG_N and 500 <= len(plot) <= 2000
    stored = block[:, 4].astype(np.float32)  # qd_rad_s as stored
    assert plot["qd_rad_s"].max() == stored.max() and plot["qd_rad_s"].min() == stored.min()
    short = history.get_samples_decimated(ids(history)["short"], points=400)
    assert short.decimated and len(short) <= 400


def test_export_and_progress(history: HistoryQueries, recorded: Recorded) -> None:
    out = io.StringIO()
    assert history.export_csv(ids(history)["short"], out) == SHORT_N
    lines = out.getvalue().splitlines()
    assert len(lines) == SHORT_N + 1 and lines[0].startswith("tick,t_s,")
    assert lines[2].split(",")[0] == "1"
    a = history.get_subject_by_code("P-A")
    progress = history.progress(a.id)
    assert [p.session.uuid for p in progress] == [recorded.uuids["long"], recorded.uuids["short"]]
    assert [p.session.summary.n_samples for p in progress] == [LONG_N, SHORT_N]
    assert all(p.session.summary.rmse_rad is not None and p.session.summary.rmse_rad > 0 for p in progress)
    assert all(p.metrics.rom_rad is not None and p.metrics.rom_rad > 0 for p in progress)
    with pytest.raises(NotFoundError):
        history.progress(10**9)


def test_csv_to_a_path(history: HistoryQueries, tmp_path: Path) -> None:
    target = tmp_path / "other.csv"
    assert history.export_csv(ids(history)["other"], target) == SHORT_N
    assert target.read_text().count("\n") == SHORT_N + 1
