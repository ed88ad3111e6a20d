"""Sessions: start, stop, limit changes, history, samples and CSV export."""

from __future__ import annotations

import asyncio
import pathlib
import time
from collections.abc import Iterator
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, status
from fastapi.responses import FileResponse, StreamingResponse

from server import session_requests
from server.convert import event_out, session_out
from server.deps import ServiceDep, SettingsDep, StoreDep
from server.errors import WRITE, answers, field_error, require_room_to_record, require_writable
from server.http.json_stream import columns_response
from server.schemas.clinic import UUID_PATTERN
from server.schemas.common import MAX_ID, PathId
from server.schemas.sessions import LimitsPatch, SessionList, SessionOut, SessionStart, StopAnswer
from sessions.errors import NotFoundError
from sessions.export import csv_header, csv_metadata, csv_rows
from sessions.history import HistoryQueries
from sessions.status import SessionStatus
from sessions.storage.values import to_db_time

router = APIRouter(prefix="/api/sessions", tags=["sessions"])

SessionId = PathId
MAX_UNIX_S = 253_402_300_799.0
"""9999-12-31T23:59:59Z: the latest time a history filter may name."""
MAX_SESSION_S = 1e9
"""Largest session time a sample window may name."""


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=SessionOut,
    responses=answers(*WRITE, 404, 409, 503, 507),
    dependencies=[Depends(require_room_to_record)],
)
def start_session(body: SessionStart, service: ServiceDep) -> dict[str, Any]:
    """Start a session (409 when one runs or the start is refused, 422 naming a bad field)."""
    return session_out(session_requests.start_session(service, body))


@router.get("", response_model=SessionList, responses=answers(422, 503))
def list_sessions(
    store: StoreDep,
    subject_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    status_: Annotated[SessionStatus | None, Query(alias="status")] = None,
    controller: str | None = None,
    since: str | None = None,
    until: str | None = None,
    device_id: Annotated[str | None, Query(pattern=UUID_PATTERN)] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 50,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> dict[str, Any]:
    """Sessions, newest first, filtered (``since``/``until``: ISO 8601 or Unix seconds; ``device_id``:
    the recording device) and paged."""
    filters: dict[str, Any] = {"subject_id": subject_id, "status": status_, "controller": controller}
    filters["device_id"] = device_id
    filters["since"] = parse_time(since, "since")
    filters["until"] = parse_time(until, "until")
    items = store.queries.list_sessions(**filters, limit=limit, offset=offset)
    with store.reader() as reader:
        total = reader.count_sessions(**filters)
    return {"items": [session_out(s) for s in items], "total": total}


def parse_time(value: str | None, name: str) -> str | float | None:
    """A history filter's time: Unix seconds or ISO 8601 text (422 naming the query parameter otherwise)."""
    if value is None:
        return None
    try:
        seconds = float(value)
    except ValueError:
        pass
    else:
        if not 0.0 <= seconds <= MAX_UNIX_S:  # also NaN and infinities
            raise field_error(("query", name), f"Unix seconds must be within [0, {MAX_UNIX_S:.0f}]", value)
        return seconds
    try:
        to_db_time(value)
    except (ValueError, OverflowError):
        raise field_error(("query", name), "is neither an ISO 8601 time nor Unix seconds", value) from None
    return value


@router.get("/{session_id}", response_model=SessionOut, responses=answers(404, 422, 503))
def get_session(session_id: SessionId, store: StoreDep) -> dict[str, Any]:
    """One session (404 when missing)."""
    return session_out(store.queries.get_session(session_id))


@router.post(
    "/{session_id}/stop",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=StopAnswer,
    responses=answers(*WRITE, 404, 409, 503),
)
async def stop_session(session_id: SessionId, service: ServiceDep) -> StopAnswer:
    """Stop the running session through the safe stop (409 when it is not running).

    Answered on the event loop, never behind the route threads (PDFs, history reads):
    the running session's stop is one command to its loop. Only the refusal of another
    session reads the store, in a thread.
    """
    accepted_wall_time = time.time()
    state = service.stop_if_running(session_id)
    if state is None:
        state = await asyncio.to_thread(service.stop, session_id)
    return StopAnswer(id=session_id, state=state, accepted_wall_time=accepted_wall_time)


@router.patch(
    "/{session_id}/limits", responses=answers(*WRITE, 404, 409, 503), dependencies=[Depends(require_writable)]
)
def patch_limits(session_id: SessionId, body: LimitsPatch, service: ServiceDep) -> dict[str, Any]:
    """Change gain and/or safety limits of the running session; applied at the next tick."""
    return session_requests.update_limits(service, session_id, body)


@router.get("/{session_id}/events", responses=answers(404, 422, 503))
def list_events(session_id: SessionId, store: StoreDep) -> list[dict[str, Any]]:
    """A session's events in tick order."""
    return [event_out(e) for e in store.queries.list_events(session_id)]


@router.get("/{session_id}/samples", responses=answers(404, 422, 503))
def get_samples(
    session_id: SessionId,
    store: StoreDep,
    points: Annotated[int, Query(ge=4, le=200_000)] = 2000,
    t0: Annotated[float | None, Query(allow_inf_nan=False, ge=-MAX_SESSION_S, le=MAX_SESSION_S)] = None,
    t1: Annotated[float | None, Query(allow_inf_nan=False, ge=-MAX_SESSION_S, le=MAX_SESSION_S)] = None,
) -> StreamingResponse:
    """Samples: decimated to ``points`` (min/max kept), or full resolution within ``[t0, t1]`` s.

    The answer is streamed (a full-resolution window may hold millions of values).
    """
    if (t0 is None) != (t1 is None):
        raise field_error(("query", "t1" if t1 is None else "t0"), "t0 and t1 go together")
    if t0 is not None and t1 is not None:
        if t1 < t0:
            raise field_error(("query", "t1"), "must not be before t0", t1)
        cols = store.queries.get_samples_window(session_id, t0, t1)
    else:
        cols = store.queries.get_samples_decimated(session_id, points)
    extra = {"decimated": cols.decimated, "source_samples": cols.source_samples}
    return columns_response(cols.columns, extra)


def _csv_chunks(reader: HistoryQueries, session_id: int, metadata: list[str]) -> Iterator[str]:
    try:
        yield "".join(metadata) + csv_header(with_error=True)
        for cols in reader.iter_chunks(session_id):
            yield csv_rows(cols, with_error=True)
    finally:
        reader.close()


@router.get("/{session_id}/trace", response_class=FileResponse, responses=answers(404, 422))
def get_trace(session_id: SessionId, store: StoreDep, settings: SettingsDep) -> FileResponse:
    """The session's CAN trace (``.asc``), when the server wrote one (``--can-trace DIR``)."""
    path = store.queries.get_session(session_id).config.get("can_trace")
    folder = settings.can_trace_dir
    trace = pathlib.Path(path) if isinstance(path, str) else None
    if trace is None or folder is None or trace.parent.resolve() != folder.resolve() or not trace.is_file():
        raise NotFoundError("CAN trace of session", session_id)
    return FileResponse(trace, media_type="text/plain", filename=trace.name)


@router.get("/{session_id}/export.csv", response_class=StreamingResponse, responses=answers(404, 422, 503))
def export_csv(session_id: SessionId, store: StoreDep) -> StreamingResponse:
    """All samples as CSV, streamed one chunk at a time.

    Commented metadata lines first (``# key: value``: patient, outcome, law, limits...),
    then the header: the sample field names and ``error_rad``.
    """
    info = store.queries.get_session(session_id)
    metadata = csv_metadata(info, store.queries.get_notes(session_id))
    reader = store.reader()
    return StreamingResponse(
        _csv_chunks(reader, session_id, metadata),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="session-{session_id}.csv"'},
    )
