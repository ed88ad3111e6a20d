"""Protocols (saved exercises), session notes and ratings, and a patient's progress."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from server.schemas.common import Body, Finite, Id
from server.schemas.sessions import SessionSettings

INITIALS_PATTERN = r"^([A-Za-z][A-Za-z.\- ]{0,7})?$"


class ProtocolCreate(Body):
    """``POST /api/protocols``: a named exercise, one patient's (``subject_id``) or shared (null)."""

    name: str = Field(min_length=1, max_length=80)
    subject_id: Id | None = Field(None, description="The patient it belongs to; null: shared by every patient")
    description: str = Field("", max_length=2000)
    settings: SessionSettings = Field(default_factory=lambda: SessionSettings())


class ProtocolPatch(Body):
    """``PATCH /api/protocols/{id}``: any field; ``settings`` replaces the whole set."""

    name: str | None = Field(None, min_length=1, max_length=80)
    subject_id: Id | None = None
    description: str | None = Field(None, max_length=2000)
    settings: SessionSettings | None = None


class ProtocolOut(BaseModel):
    """A protocol as the API returns it (``settings`` as given when saved)."""

    id: int
    name: str
    subject_id: int | None
    description: str
    settings: dict[str, Any]
    created_at: str | None
    updated_at: str | None
    uuid: str | None


class ProtocolStart(Body):
    """``POST /api/protocols/{id}/start``: the patient to run it for."""

    subject_id: Id


class NotesBody(Body):
    """``PUT /api/sessions/{id}/notes``: the whole record (fields left out are cleared)."""

    note: str = Field("", max_length=4000)
    borg_cr10: Finite | None = Field(None, ge=0, le=10, description="Perceived effort, Borg CR10 (0-10)")
    pain_nrs: int | None = Field(None, ge=0, le=10, description="Pain, numeric rating scale (0-10)")
    therapist_initials: str = Field("", pattern=INITIALS_PATTERN, max_length=8)


class NotesOut(BaseModel):
    """A session's notes and ratings (``updated_at`` null: nothing written yet)."""

    session_id: int
    note: str
    borg_cr10: float | None
    pain_nrs: int | None
    therapist_initials: str
    updated_at: str | None


class ConfigLine(BaseModel):
    """One line of a session's configuration in words."""

    section: str
    label: str
    value: str
    engineering: bool = False
    """An engineer's line (the control law, its starting gains): folded on the page, not in the report."""
