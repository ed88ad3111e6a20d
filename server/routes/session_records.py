"""What is kept with a session after it: notes and ratings, its configuration in words, its report, a repeat."""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, Depends
from fastapi.responses import Response

from server import session_requests
from server.convert import event_out, session_out
from server.deps import NotesDep, PdfDep, ServiceDep, StoreDep
from server.errors import WRITE, ConflictError, answers, require_room_to_record, require_writable
from server.schemas.common import PathId
from server.schemas.records import ConfigLine, NotesBody, NotesOut
from server.schemas.sessions import SessionOut, SessionStart
from sessions.reports.session_pdf import session_pdf
from sessions.store_roles import HistoryStore
from sessions.wording import config_lines

router = APIRouter(prefix="/api/sessions", tags=["sessions"])

SessionId = PathId
REPORT_POINTS = 1500


@router.get("/{session_id}/notes", response_model=NotesOut, responses=answers(404, 422, 503))
def get_notes(session_id: SessionId, store: StoreDep) -> dict[str, Any]:
    """The session's note, effort (Borg CR10) and pain (0-10) ratings and the therapist's initials."""
    return store.queries.get_notes(session_id).to_dict()


@router.put(
    "/{session_id}/notes",
    response_model=NotesOut,
    responses=answers(*WRITE, 404, 503, 507),
    dependencies=[Depends(require_writable)],
)
def put_notes(session_id: SessionId, body: NotesBody, notes: NotesDep) -> dict[str, Any]:
    """Write the notes and ratings (the whole record; editable at any time, also after the session)."""
    return notes.save_notes(
        session_id,
        note=body.note,
        borg_cr10=body.borg_cr10,
        pain_nrs=body.pain_nrs,
        therapist_initials=body.therapist_initials.strip(),
    ).to_dict()


@router.get("/{session_id}/configuration", response_model=list[ConfigLine], responses=answers(404, 422, 503))
def get_configuration(session_id: SessionId, store: StoreDep) -> list[dict[str, Any]]:
    """The session's configuration in words (exercise, assistance, safety, session)."""
    return config_lines(store.queries.get_session(session_id).config)


@router.get(
    "/{session_id}/report.pdf",
    response_class=Response,
    responses={**answers(404, 422, 429, 503), 200: {"content": {"application/pdf": {}}}},
)
async def get_report(session_id: SessionId, store: StoreDep, pdfs: PdfDep) -> Response:
    """The one-page session report (PDF): patient, protocol, outcome, summary, plots, notes, events.

    Rendered in a worker process (``server.jobs.pdfs``); 429 with ``Retry-After`` while as
    many PDFs as the server makes at once are queued.
    """
    inputs = await asyncio.to_thread(_report_inputs, store, session_id)
    pdf = await pdfs.render(session_pdf, *inputs)
    name = f"session-{session_id}-report.pdf"
    return Response(
        pdf, media_type="application/pdf", headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )


def _report_inputs(store: HistoryStore, session_id: int) -> tuple[Any, ...]:
    q = store.queries
    info = q.get_session(session_id)
    events = [event_out(e) for e in q.list_events(session_id)]
    samples = q.get_samples_decimated(session_id, REPORT_POINTS).columns
    subject = None if info.subject_id is None else q.get_subject(info.subject_id).to_dict()
    return info, q.get_notes(session_id), events, samples, q.session_metrics(session_id), subject


@router.post(
    "/{session_id}/repeat",
    status_code=201,
    response_model=SessionOut,
    responses=answers(*WRITE, 404, 409, 503, 507),
    dependencies=[Depends(require_room_to_record)],
)
def repeat_session(session_id: SessionId, store: StoreDep, service: ServiceDep) -> dict[str, Any]:
    """Start a new session for the same patient with the same settings as this one (and its protocol)."""
    info = store.queries.get_session(session_id)
    request = info.config.get("request")
    if info.subject_id is None or not isinstance(request, dict):
        raise ConflictError(f"session {session_id} has no recorded request to repeat")
    start = SessionStart.model_validate({**request, "subject_id": info.subject_id})
    protocol = info.config.get("protocol")
    return session_out(
        session_requests.start_session(service, start, protocol=protocol if isinstance(protocol, dict) else None)
    )
