"""A patient's progress: each kind of session for what it is."""

from __future__ import annotations

from sessions import SessionStore
from sessions.progress import SERIES, progress_answer
from testbed.synthetic import sample_block


def test_a_pendulum_test_is_no_exercise_point(store: SessionStore) -> None:
    subject = store.create_subject("PR-1", body_mass_kg=70.0, height_m=1.75)
    kinds = {}
    for kind in ("sine", "pendulum", "sine"):
        sid = store.create_session(subject.id, {}, trajectory_kind=kind, controller="apsmc")
        store.append_samples(sid, sample_block(0, 3000))
        store.finish_session(sid, "completed" if kind == "sine" else "stopped", "done")
        kinds[sid] = kind
    points = progress_answer({"id": subject.id}, store.queries.progress(subject.id))["points"]
    assert [kinds[p["session_id"]] for p in points] == ["sine", "pendulum", "sine"]
    exercise, pendulum = points[0], points[1]
    assert exercise["exercise"] is True and exercise["rom_deg"] is not None and exercise["rmse_deg"] is not None
    # Its swing is not a range of motion reached, and it tracked nothing.
    assert pendulum["exercise"] is False
    assert all(pendulum[key] is None for key, *_ in SERIES), {key: pendulum[key] for key, *_ in SERIES}
    assert pendulum["status"] == "stopped" and pendulum["duration_s"] is not None
