"""Shared field types.

Booleans are not numbers here: JSON ``true`` in a number field answers 422 (pydantic
would otherwise read it as 1); :class:`Body` refuses them before the field's own
checks, which keeps the fields' JSON schemas plain. Every integer that reaches SQLite
is bounded (:data:`MAX_ID`), so an oversized one answers 422 instead of overflowing
the column.
"""

from __future__ import annotations

import math
import types
import typing
from typing import Annotated, Any, ClassVar

from fastapi import Path
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationInfo, field_validator

from control_core.validation import Domain

MAX_ID = 2**53 - 1
"""Largest id, offset or count a request may carry: within SQLite's INTEGER, and exact as a
JSON number in every client (JavaScript's largest safe integer)."""

Finite = Annotated[float, Field(allow_inf_nan=False)]
"""A finite number (JSON may carry NaN or Infinity through Python's parser)."""

Id = Annotated[int, Field(ge=1, le=MAX_ID)]
"""A row id in a request body (1 .. 2^53 - 1)."""


def within(domain: Domain, default: Any = None, **extra: Any) -> Any:
    """A field bounded by the domain a core dataclass declares for it (the schema restates no bound)."""
    return Field(
        default,
        gt=domain.lo if domain.lo_open else None,
        ge=None if domain.lo_open else domain.lo,
        le=domain.hi if math.isfinite(domain.hi) else None,
        **extra,
    )


def _digits_only(value: Any) -> Any:
    """A path's id as it is written: ASCII digits only (pydantic would read " 6" or a tab and 6 as 6)."""
    if isinstance(value, str) and not (value.isascii() and value.isdigit()):
        raise ValueError("must be a whole number written in digits")
    return value


PathId = Annotated[int, BeforeValidator(_digits_only), Path(ge=1, le=MAX_ID)]
"""A row id in a path (1 .. 2^53 - 1, digits only): every route's ``{session_id}``, ``{subject_id}``..."""


def is_number_type(annotation: Any) -> bool:
    """True for ``int``, ``float``, their ``Annotated`` forms and optional forms of them."""
    if typing.get_origin(annotation) is Annotated:
        return is_number_type(typing.get_args(annotation)[0])
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return any(is_number_type(member) for member in typing.get_args(annotation))
    return annotation in (int, float)


class Body(BaseModel):
    """Base of request bodies: unknown fields are refused, booleans and text are not numbers."""

    model_config = ConfigDict(extra="forbid")

    numbers_from_text: ClassVar[bool] = False
    """True for a model of query parameters (they arrive as text): text is then read as a number."""

    @field_validator("*", mode="before")
    @classmethod
    def _refuse_bool_for_number(cls, value: Any, info: ValidationInfo) -> Any:
        refused = bool if cls.numbers_from_text else bool | str
        if isinstance(value, refused) and info.field_name is not None:
            field = cls.model_fields.get(info.field_name)
            if field is not None and is_number_type(field.annotation):
                kind = "a boolean" if isinstance(value, bool) else "text"
                raise ValueError(f"must be a number, not {kind}")
        return value


def set_fields(model: BaseModel) -> dict[str, Any]:
    """The fields a client actually gave (None stands for "not given")."""
    return {k: v for k, v in model.model_dump(exclude_unset=True).items() if v is not None}
