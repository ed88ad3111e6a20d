"""A patient's progress across sessions: the measures per session (JSON) and the progress report (PDF)."""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from server.convert import subject_out
from server.deps import PdfDep, StoreDep
from server.errors import answers
from server.routes.sessions import parse_time
from server.schemas.common import PathId
from sessions.progress import ExtraSeries, ExtraSeriesSource, progress_answer
from sessions.reports.progress_pdf import progress_pdf
from sessions.store_roles import HistoryStore

router = APIRouter(prefix="/api/subjects", tags=["progress"])

SubjectId = PathId


def _answer(
    request: Request, store: HistoryStore, subject_id: int, since: str | None, until: str | None
) -> dict[str, Any]:
    q = store.queries
    entries = q.progress(subject_id, since=parse_time(since, "since"), until=parse_time(until, "until"))
    sources: list[ExtraSeriesSource] = getattr(request.app.state, "progress_sources", [])
    extra: list[ExtraSeries] = [series for source in sources for series in source(q, subject_id, entries)]
    return progress_answer(subject_out(q.get_subject(subject_id)), entries, extra)


@router.get("/{subject_id}/progress", responses=answers(404, 422, 503))
def get_progress(
    subject_id: SubjectId,
    request: Request,
    store: StoreDep,
    since: Annotated[str | None, Query(description="ISO 8601 date/time or Unix seconds")] = None,
    until: Annotated[str | None, Query(description="ISO 8601 date/time or Unix seconds (exclusive)")] = None,
) -> dict[str, Any]:
    """The patient's ended sessions, oldest first: range of motion, RMSE, torque, end gains, ratings.

    ``series`` describes the plotted measures; ``extra_series`` holds measures other parts
    of the software add (the pendulum test's passive dynamics), each with its points.
    """
    return _answer(request, store, subject_id, since, until)


@router.get(
    "/{subject_id}/progress.pdf",
    response_class=Response,
    responses={**answers(404, 422, 429, 503), 200: {"content": {"application/pdf": {}}}},
)
async def get_progress_report(
    subject_id: SubjectId,
    request: Request,
    store: StoreDep,
    pdfs: PdfDep,
    since: str | None = None,
    until: str | None = None,
) -> Response:
    """The progress report over ``[since, until)`` (PDF); 429 with ``Retry-After`` while PDFs are queued."""
    answer = await asyncio.to_thread(_answer, request, store, subject_id, since, until)
    pdf = await pdfs.render(progress_pdf, answer, since, until)
    name = f"progress-{answer['subject']['code']}.pdf"
    return Response(
        pdf, media_type="application/pdf", headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )
