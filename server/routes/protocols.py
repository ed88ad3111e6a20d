"""Protocols: saved exercises (a session's settings), one patient's or shared, and starting one."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, status
from pydantic import ValidationError

from server import session_requests
from server.convert import session_out
from server.deps import ProtocolsDep, ServiceDep, StoreDep
from server.errors import WRITE, ConflictError, answers, field_error, require_room_to_record, require_writable
from server.schemas.common import MAX_ID, PathId
from server.schemas.records import ProtocolCreate, ProtocolOut, ProtocolPatch, ProtocolStart
from server.schemas.sessions import SessionOut, SessionStart
from sessions.errors import NotFoundError
from sessions.store_roles import HistoryStore

router = APIRouter(prefix="/api/protocols", tags=["protocols"])

ProtocolId = PathId
WRITES = [Depends(require_writable)]


def _settings(body: ProtocolCreate | ProtocolPatch) -> dict[str, Any]:
    """The settings as given (unset fields stay unset: they take the defaults when it runs)."""
    assert body.settings is not None
    return body.settings.model_dump(mode="json", exclude_unset=True)


def _require_subject(store: HistoryStore, subject_id: int | None) -> None:
    """A 422 at ``subject_id`` when it names no patient (the protocol itself is there)."""
    if subject_id is None:
        return
    try:
        store.queries.get_subject(subject_id)
    except NotFoundError:
        raise field_error(("body", "subject_id"), f"no patient with id {subject_id}", subject_id) from None


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=ProtocolOut,
    responses=answers(*WRITE, 503, 507),
    dependencies=WRITES,
)
def create_protocol(body: ProtocolCreate, store: StoreDep, protocols: ProtocolsDep) -> dict[str, Any]:
    """Save a protocol (422 at ``subject_id`` when it names no patient)."""
    _require_subject(store, body.subject_id)
    record = protocols.create_protocol(
        body.name, _settings(body), subject_id=body.subject_id, description=body.description
    )
    return record.to_dict()


@router.get("", response_model=list[ProtocolOut], responses=answers(422, 503))
def list_protocols(
    store: StoreDep,
    subject_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    shared: bool = True,
) -> list[dict[str, Any]]:
    """Protocols by name: the shared ones and, with ``subject_id``, that patient's (``shared=false``: only theirs)."""
    return [p.to_dict() for p in store.queries.list_protocols(subject_id=subject_id, shared=shared)]


@router.get("/{protocol_id}", response_model=ProtocolOut, responses=answers(404, 422, 503))
def get_protocol(protocol_id: ProtocolId, store: StoreDep) -> dict[str, Any]:
    """One protocol."""
    return store.queries.get_protocol(protocol_id).to_dict()


@router.patch(
    "/{protocol_id}", response_model=ProtocolOut, responses=answers(*WRITE, 404, 503, 507), dependencies=WRITES
)
def patch_protocol(
    protocol_id: ProtocolId, body: ProtocolPatch, store: StoreDep, protocols: ProtocolsDep
) -> dict[str, Any]:
    """Change some fields (``subject_id: null`` makes it shared). Recorded sessions keep what they ran."""
    given = body.model_fields_set
    _require_subject(store, body.subject_id if "subject_id" in given else None)
    changes: dict[str, Any] = {name: getattr(body, name) for name in ("name", "description") if name in given}
    if "subject_id" in given:
        changes["subject_id"] = body.subject_id
    if "settings" in given and body.settings is not None:
        changes["settings"] = _settings(body)
    return protocols.update_protocol(protocol_id, **changes).to_dict()


@router.delete(
    "/{protocol_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses=answers(*WRITE, 404, 503, 507),
    dependencies=WRITES,
)
def delete_protocol(protocol_id: ProtocolId, protocols: ProtocolsDep) -> None:
    """Delete a protocol; sessions started from it keep their own copy of its settings."""
    protocols.delete_protocol(protocol_id)


@router.post(
    "/{protocol_id}/start",
    status_code=status.HTTP_201_CREATED,
    response_model=SessionOut,
    responses=answers(*WRITE, 404, 409, 422, 503, 507),
    dependencies=[Depends(require_room_to_record)],
)
def start_protocol(
    protocol_id: ProtocolId, body: ProtocolStart, store: StoreDep, service: ServiceDep
) -> dict[str, Any]:
    """Start a session of this protocol for a patient (as ``POST /api/sessions`` with its settings).

    404 when the protocol does not exist; 422 at ``subject_id`` when the patient does not.
    """
    protocol = store.queries.get_protocol(protocol_id)
    try:
        store.queries.get_subject(body.subject_id)
    except NotFoundError:
        raise field_error(("body", "subject_id"), f"no patient with id {body.subject_id}") from None
    try:
        start = SessionStart.model_validate({**protocol.settings, "subject_id": body.subject_id})
    except ValidationError as exc:
        raise ConflictError(
            f"protocol {protocol.name!r} no longer fits this software: {exc.errors()[0]['msg']}"
        ) from None
    return session_out(
        session_requests.start_session(service, start, protocol={"id": protocol.id, "name": protocol.name})
    )
