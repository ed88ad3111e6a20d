"""Population sweeps: start one in a worker process, follow it, fetch its results, cancel it."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Request, status
from fastapi.responses import FileResponse

from server.deps import StoreDep
from server.errors import WRITE, answers, require_writable
from server.jobs.sweep_request import check_sweep
from server.jobs.sweeps import SweepService, missing_modules, require_extra
from server.schemas.common import PathId
from server.schemas.sweeps import SweepBody, SweepOut

router = APIRouter(prefix="/api/sweeps", tags=["sweeps"])

SweepId = PathId


def _sweeps(request: Request) -> SweepService:
    sweeps: SweepService = request.app.state.sweeps
    return sweeps


@router.get("/options", responses=answers(503))
def options() -> dict[str, Any]:
    """What a sweep can vary (names, labels in words, domains, defaults), its laws and tests; 503 without the extra."""
    require_extra()
    from sweeps.config import SWEEP_KEYS, TESTS
    from sweeps.parameters import LABELS, defaults, domains

    known = {}
    for preset in ("default", "paper"):
        values = defaults(preset)
        known[preset] = {
            name: {
                "label": LABELS[name],
                "min": d.lo,
                "max": d.hi,
                "lo_open": d.lo_open,
                "integer": d.integer,
                "default": values.get(name),
            }
            for name, d in domains(preset).items()
        }
    return {"parameters": known, "sweep": SWEEP_KEYS, "tests": list(TESTS), "sensitivity": not missing_modules(True)}


@router.post(
    "",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=SweepOut,
    responses=answers(*WRITE, 404, 409, 503),
    dependencies=[Depends(require_writable)],
)
def start_sweep(body: SweepBody, store: StoreDep, request: Request) -> dict[str, Any]:
    """Check a sweep (422 naming the field) and start it in a worker process (409 while one runs)."""
    doc = body.model_dump()
    require_extra(sensitivity=bool(doc["sweep"].get("sensitivity")))
    text, info = check_sweep(doc, store)
    return _sweeps(request).start(text, info)


@router.get("", response_model=list[SweepOut])
def list_sweeps(request: Request) -> list[dict[str, Any]]:
    """Every sweep of this server, newest first."""
    return _sweeps(request).list()


@router.get("/{sweep_id:int}", response_model=SweepOut, responses=answers(404, 422))
def get_sweep(sweep_id: SweepId, request: Request) -> dict[str, Any]:
    """A sweep's state and progress."""
    return _sweeps(request).status(sweep_id)


@router.post("/{sweep_id:int}/cancel", status_code=status.HTTP_202_ACCEPTED, response_model=SweepOut,
             responses=answers(*WRITE, 404, 409, 503), dependencies=[Depends(require_writable)])  # fmt: skip
def cancel_sweep(sweep_id: SweepId, request: Request) -> dict[str, Any]:
    """Stop a running sweep after its chunk in progress (the finished chunks stay)."""
    return _sweeps(request).cancel(sweep_id)


@router.delete(
    "/{sweep_id:int}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses=answers(*WRITE, 404, 409, 503),
    dependencies=[Depends(require_writable)],
)
def delete_sweep(sweep_id: SweepId, request: Request) -> None:
    """Delete a sweep's folder (409 while it runs)."""
    _sweeps(request).delete(sweep_id)


@router.get("/{sweep_id:int}/results", responses=answers(404, 409, 422))
def sweep_results(sweep_id: SweepId, request: Request) -> dict[str, Any]:
    """A finished sweep's summary (the report's numbers), per-case values and files (409 before)."""
    return _sweeps(request).results(sweep_id)


@router.get("/{sweep_id:int}/files/{name}", responses=answers(404, 422))
def sweep_file(sweep_id: SweepId, name: str, request: Request) -> FileResponse:
    """Download ``report.md``, ``cases.parquet``, ``sweep.toml``, ``summary.json`` or a figure."""
    path = _sweeps(request).file(sweep_id, name)
    media = {".md": "text/markdown", ".png": "image/png", ".json": "application/json", ".toml": "application/toml"}
    return FileResponse(path, media_type=media.get(path.suffix, "application/octet-stream"), filename=name)
