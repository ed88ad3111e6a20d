"""Subjects: pseudonymous codes, anthropometry and plant overrides."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, status

from server.build import subject_params
from server.convert import subject_out
from server.deps import PatientRemovalDep, PatientsDep, StoreDep
from server.errors import WRITE, ConflictError, answers, require_writable
from server.schemas.common import MAX_ID, PathId, set_fields
from server.schemas.subjects import SubjectCreate, SubjectOut, SubjectPatch
from sessions.errors import NotFoundError, ReadOnlyStoreError, StoreError, SubjectHasSessionsError

router = APIRouter(prefix="/api/subjects", tags=["subjects"])

SubjectId = PathId
WRITES = [Depends(require_writable)]


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=SubjectOut,
    responses=answers(*WRITE, 409, 503, 507),
    dependencies=WRITES,
)
def create_subject(body: SubjectCreate, patients: PatientsDep) -> dict[str, Any]:
    """Add a subject (409 when the code is taken; 422 when its parameters do not fit together)."""
    overrides = set_fields(body.plant_overrides)
    subject_params(body.code, body.body_mass_kg, body.height_m, overrides)
    record = patients.create_subject(
        body.code,
        body_mass_kg=body.body_mass_kg,
        height_m=body.height_m,
        plant_overrides=overrides,
        notes=body.notes,
        affected_side=body.affected_side,
        diagnosis=body.diagnosis,
    )
    return subject_out(record)


@router.get("", response_model=list[SubjectOut], responses=answers(422, 503))
def list_subjects(
    store: StoreDep,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
    search: Annotated[str | None, Query(max_length=100)] = None,
) -> list[dict[str, Any]]:
    """Subjects (patients), by code, with their last session; ``search`` looks in code, diagnosis and notes."""
    records = store.queries.list_subjects(limit=limit, offset=offset, search=search)
    last = store.queries.last_sessions([s.id for s in records])
    return [subject_out(s, last.get(s.id)) for s in records]


@router.get("/{subject_id}", response_model=SubjectOut, responses=answers(404, 422, 503))
def get_subject(subject_id: SubjectId, store: StoreDep) -> dict[str, Any]:
    """One subject (404 when missing)."""
    return subject_out(store.queries.get_subject(subject_id), store.queries.last_sessions([subject_id]).get(subject_id))


@router.patch(
    "/{subject_id}", response_model=SubjectOut, responses=answers(*WRITE, 404, 409, 503, 507), dependencies=WRITES
)
def patch_subject(subject_id: SubjectId, body: SubjectPatch, store: StoreDep, patients: PatientsDep) -> dict[str, Any]:
    """Change some fields; ``plant_overrides`` replaces the whole set of overrides."""
    current = store.queries.get_subject(subject_id)
    changes: dict[str, Any] = {k: v for k, v in body.model_dump(exclude_unset=True).items() if v is not None}
    if body.plant_overrides is not None:
        changes["plant_overrides"] = set_fields(body.plant_overrides)
    subject_params(
        changes.get("code", current.code),
        changes.get("body_mass_kg", current.body_mass_kg),
        changes.get("height_m", current.height_m),
        changes.get("plant_overrides", current.plant_overrides),
    )
    record = patients.update_subject(subject_id, **changes)
    return subject_out(record, store.queries.last_sessions([subject_id]).get(subject_id))


@router.delete(
    "/{subject_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses=answers(*WRITE, 404, 409, 503, 507),
    dependencies=WRITES,
)
def delete_subject(subject_id: SubjectId, removal: PatientRemovalDep, cascade: bool = False) -> None:
    """Delete a subject (409 when it has sessions, unless ``cascade=true``, or one is recording)."""
    try:
        removal.delete_subject(subject_id, cascade=cascade)
    except (NotFoundError, SubjectHasSessionsError, ReadOnlyStoreError):
        raise
    except StoreError as exc:
        raise ConflictError(str(exc)) from None
