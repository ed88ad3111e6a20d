"""``POST /api/sweeps``: the sweep's TOML document as JSON (see docs/sweep.md and docs/api.md)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from server.schemas.common import Body


class SweepBody(Body):
    """A sweep: its ``[sweep]`` options, populations, parameter distributions and supervisor limits.

    The tables are checked by the sweep's own configuration parser (each refusal names
    its field); a population may be ``{"subject_id": <stored subject>, "spread": 0.2}``.
    """

    sweep: dict[str, Any] = Field(default_factory=dict, description="cases, seed, laws, tests, preset, ...")
    subjects: dict[str, dict[str, Any]] = Field(
        description='populations: {"A": {"around": "A", "spread": 0.2}, "S01": {"subject_id": 3, "spread": 0.2}}'
    )
    parameters: dict[str, Any] = Field(
        default_factory=dict, description='distributions: {"plant.J": {"dist": "uniform", "min": 0.3, "max": 0.5}}'
    )
    supervisor: dict[str, Any] = Field(default_factory=dict, description="safety limits of the supervisor")


class SweepOut(BaseModel):
    """A sweep's state and progress (``done`` of ``total`` chunks)."""

    id: int
    state: str = Field(description="starting, running, cancelling, done, cancelled, failed or interrupted")
    pid: int | None = Field(None, description="the worker process that runs it (never the server's)")
    worker_pid: int | None = None
    done: int | None = None
    total: int | None = None
    label: str | None = None
    started_at: float | None = None
    ended_at: float | None = None
    error: str | None = None
    priority: dict[str, Any] | None = None
    rows: int | None = None
    request: dict[str, Any] = Field(default_factory=dict)
