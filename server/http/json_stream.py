"""Large JSON answers written in pieces, so no single step holds the interpreter lock long.

``json.dumps`` of a full-resolution window (millions of floats) is one C call that
holds the interpreter lock for as long as it runs (1.5 s for 2.8 million floats on the
target): every other thread of the server, the e-stop listener's included, waits for
it. :func:`columns_response` streams an object of number arrays instead, encoding at
most :data:`SLICE_VALUES` values per step (about 2 ms); NaN and infinities become null.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
from fastapi.responses import StreamingResponse

SLICE_VALUES = 4096
"""Values encoded per step."""


def _encode_array(values: np.ndarray) -> Iterator[str]:
    yield "["
    for start in range(0, len(values), SLICE_VALUES):
        part = values[start : start + SLICE_VALUES]
        items: list[Any] = part.tolist()
        if part.dtype.kind == "f":
            for index in np.flatnonzero(~np.isfinite(part)).tolist():
                items[index] = None
        text = json.dumps(items, separators=(",", ":"))[1:-1]
        yield text if start == 0 else "," + text
    yield "]"


def encode_columns(arrays: Mapping[str, np.ndarray], extra: Mapping[str, Any]) -> Iterator[str]:
    """The JSON text of ``{**arrays as lists, **extra}``, piece by piece."""
    yield "{"
    first = True
    for name, values in arrays.items():
        yield ("" if first else ",") + json.dumps(name) + ":"
        first = False
        yield from _encode_array(np.asarray(values))
    for name, value in extra.items():
        yield ("" if first else ",") + json.dumps(name) + ":" + json.dumps(value, allow_nan=False)
        first = False
    yield "}"


def _pieces_of_a_slice(pieces: Iterator[str], slice_chars: int) -> Iterator[str]:
    """The pieces joined into parts of at least ``slice_chars`` characters.

    Starlette hands each part of a plain iterator over to its thread pool (a thread hop
    each); the ~45 small pieces of a 2000-point plot cost more in hops than in encoding.
    """
    buffer: list[str] = []
    size = 0
    for piece in pieces:
        buffer.append(piece)
        size += len(piece)
        if size >= slice_chars:
            yield "".join(buffer)
            buffer, size = [], 0
    if buffer:
        yield "".join(buffer)


def columns_response(arrays: Mapping[str, np.ndarray], extra: Mapping[str, Any]) -> StreamingResponse:
    """A streamed ``application/json`` answer of number arrays plus a few plain fields."""
    parts = _pieces_of_a_slice(encode_columns(arrays, extra), SLICE_VALUES * 20)
    return StreamingResponse(parts, media_type="application/json")
