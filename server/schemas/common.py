"""Shared field types.

Booleans are not numbers here: JSON ``true`` in a number field answers 422 (pydantic
would otherwise read it as 1). Every integer that reaches SQLite is bounded
(:data:`MAX_ID`), so an oversized one answers 422 instead of overflowing the column.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

MAX_ID = 2**63 - 1
"""Largest id, offset or count a request may carry (SQLite's INTEGER range)."""


def refuse_bool(value: Any) -> Any:
    """Let anything but a boolean through (pydantic's lax mode reads ``true`` as 1)."""
    if isinstance(value, bool):
        raise ValueError("must be a number, not a boolean")
    return value


Finite = Annotated[float, BeforeValidator(refuse_bool), Field(allow_inf_nan=False)]
"""A finite number (JSON int or float, never a boolean, NaN or Infinity)."""

Int = Annotated[int, BeforeValidator(refuse_bool)]
"""An integer, never a boolean."""

Id = Annotated[int, BeforeValidator(refuse_bool), Field(ge=1, le=MAX_ID)]
"""A row id in a request body (1 .. 2^63 - 1)."""


class Body(BaseModel):
    """Base of request bodies: unknown fields are refused."""

    model_config = ConfigDict(extra="forbid")


def set_fields(model: BaseModel) -> dict[str, Any]:
    """The fields a client actually gave (None stands for "not given")."""
    return {k: v for k, v in model.model_dump(exclude_unset=True).items() if v is not None}
