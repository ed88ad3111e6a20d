"""JSON and timestamp conversions shared by the store and the queries.

Timestamps are stored as ISO 8601 text in UTC with microseconds and an explicit
``+00:00`` offset (``2026-05-09T07:35:25.123456+00:00``). One fixed format means text
order is time order, so ``ORDER BY started_at`` and range filters work on the column
and the file stays readable with the ``sqlite3`` shell.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from typing import Any

from control_core.contract import finite_or_none
from sessions.errors import InvalidValueError


def utc_now() -> datetime:
    """The current time, timezone-aware, in UTC."""
    return datetime.now(UTC)


def to_db_time(value: datetime | str | float) -> str:
    """Normalise a time to the stored text form.

    Args:
        value: An aware datetime; a naive datetime (taken as local time); an ISO 8601
            string (naive strings taken as local time); or Unix seconds.

    Returns:
        ISO 8601 text in UTC with microseconds.

    Raises:
        InvalidValueError: ``value`` cannot be read as a time.
    """
    if isinstance(value, bool):
        raise InvalidValueError(f"not a time: {value!r}")
    if isinstance(value, (int, float)):
        moment = datetime.fromtimestamp(float(value), UTC)
    elif isinstance(value, datetime):
        moment = value
    elif isinstance(value, str):
        try:
            moment = datetime.fromisoformat(value.strip())
        except ValueError:
            raise InvalidValueError(f"not an ISO 8601 time: {value!r}") from None
    else:
        raise InvalidValueError(f"not a time: {value!r}")
    return moment.astimezone(UTC).isoformat(timespec="microseconds")


def from_db_time(value: str | datetime | None) -> datetime | None:
    """Read a stored time back: ISO text (SQLite) or a datetime (PostgreSQL); None stays None."""
    if value is None or isinstance(value, datetime):
        return value
    return datetime.fromisoformat(value)


def dumps_json(value: Any) -> str:
    """Strict JSON text: NaN and infinities become null, unknown objects ``str()``.

    SQLite's JSON functions (and browsers) refuse ``NaN``, so it never reaches the file.
    """
    return json.dumps(finite_or_none(value), default=str, allow_nan=False, sort_keys=True)


def loads_json(text: str | dict[str, Any] | list[Any] | None, default: Any = None) -> Any:
    """Parse stored JSON text (None or empty gives ``default``); PostgreSQL's jsonb comes parsed."""
    if isinstance(text, (dict, list)):
        return text
    if not text:
        return default
    return json.loads(text)
