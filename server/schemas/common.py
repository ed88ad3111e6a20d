"""Shared field types."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

Finite = Annotated[float, Field(allow_inf_nan=False)]
"""A finite float (JSON may carry NaN or Infinity through Python's parser)."""


class Body(BaseModel):
    """Base of request bodies: unknown fields are refused."""

    model_config = ConfigDict(extra="forbid")


def set_fields(model: BaseModel) -> dict[str, Any]:
    """The fields a client actually gave (None stands for "not given")."""
    return {k: v for k, v in model.model_dump(exclude_unset=True).items() if v is not None}
