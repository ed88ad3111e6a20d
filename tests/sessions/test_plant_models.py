"""Subject models over time and identifications, in a real SQLite file."""

from __future__ import annotations

from pathlib import Path

import pytest

from sessions.errors import NotFoundError, ReadOnlyStoreError, StoreError
from sessions.plant_models import IdentificationStatus
from sessions.read_only import ReadOnlyStore
from sessions.store import SessionStore


def test_models_are_versioned_with_provenance_and_accepting_updates_the_subject(tmp_path: Path) -> None:
    db = tmp_path / "m.sqlite3"
    with SessionStore(db) as store:
        subject = store.create_subject("P01", body_mass_kg=70, height_m=1.75, plant_overrides={"coulomb_nm": 0.4})
        first = store.queries.current_model(subject.id)
        assert (first.version, first.provenance, first.plant_overrides) == (1, "anthropometric", {"coulomb_nm": 0.4})
        # The same overrides again are no new version; changed ones are, entered by hand.
        store.update_subject(subject.id, plant_overrides={"coulomb_nm": 0.4})
        store.update_subject(subject.id, plant_overrides={"coulomb_nm": 0.5})
        second = store.queries.current_model(subject.id)
        assert second.version == 2 and second.provenance.startswith("entered by hand on ")
        session = store.create_session(subject.id, {"kind": "pendulum"}, period_s=0.001)
        run = store.start_identification(session, {"scale": "hold"})
        assert run.status == "running" and run.subject_id == subject.id
        with pytest.raises(StoreError, match="running, not done"):
            store.accept_identification(run.id, {"stiffness_nm_rad": 3.1}, "identified")
        done = store.finish_identification(run.id, IdentificationStatus.DONE, result={"r2": 1.4, "nan": float("nan")})
        assert done.result == {"nan": None, "r2": 1.4}
        model = store.accept_identification(run.id, {"coulomb_nm": 0.5, "stiffness_nm_rad": 3.1}, "identified from x")
        assert (model.version, model.source_session_id, model.identification_id) == (3, session, run.id)
        assert store.queries.get_subject(subject.id).plant_overrides == {"coulomb_nm": 0.5, "stiffness_nm_rad": 3.1}
        assert store.queries.get_identification(run.id).accepted_model_id == model.id
        with pytest.raises(StoreError, match="accepted already"):
            store.accept_identification(run.id, {}, "again")
        # The whole history is kept, oldest first.
        assert [m.version for m in store.queries.subject_models(subject.id)] == [1, 2, 3]
        refused = store.start_identification(session, {})
        store.finish_identification(refused.id, IdentificationStatus.REFUSED, "cannot identify: flat trace")
        with pytest.raises(StoreError, match="refused"):
            store.accept_identification(refused.id, {}, "x")
        left = store.start_identification(session, {})
        assert store.fail_unfinished_identifications() == 1
        assert store.queries.get_identification(left.id).status == "failed"
        assert [i.id for i in store.queries.list_identifications(subject_id=subject.id)] == [
            run.id,
            refused.id,
            left.id,
        ]
        with pytest.raises(NotFoundError):
            store.start_identification(9999, {})
        # Deleting the session keeps the model and its provenance text; its identifications go.
        store.delete_session(session)
        kept = store.queries.current_model(subject.id)
        assert kept.source_session_id is None and kept.provenance == "identified from x"
        assert store.queries.list_identifications(subject_id=subject.id) == []
    with ReadOnlyStore(db) as history:
        assert len(history.queries.subject_models(subject.id)) == 3
        roles = history.roles()
        assert roles.identifications is None
        with pytest.raises(ReadOnlyStoreError, match="read-only"):
            roles.need(roles.identifications, "identifications")
