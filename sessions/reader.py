"""The history of the device's SQLite file: :class:`SessionReader`.

The queries themselves are :class:`sessions.history.HistoryQueries` (shared with the
clinic's PostgreSQL); this module opens the read-only SQLite connection they run on.

Concurrency: a :class:`SessionReader` holds one read-only connection and serialises
its calls with a lock, so it may be shared between threads; for parallel reads open
one reader per thread (connections are cheap). Each call sees the data committed when
it starts; the recorder's commits never block a reader (WAL).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from control_core.actuators.profile import DeviceProfile
from sessions.errors import SchemaError
from sessions.history import RAW_DECIMATION_MAX_SAMPLES, HistoryQueries
from sessions.storage.connection import connect_reader
from sessions.storage.migrations import LATEST_VERSION, check_not_newer
from sessions.storage.overview import OVERVIEW_FIELDS


class SessionReader(HistoryQueries):
    """Read-only access to a session database.

    Args:
        path: An existing database file at the current schema version.

    Raises:
        NotFoundError: The file does not exist.
        SchemaError: The file is older (open it once with ``SessionStore`` to migrate)
            or newer than this software.
    """

    SESSION_FROM = (
        " FROM sessions AS s LEFT JOIN subjects AS subj ON subj.id = s.subject_id CROSS JOIN device_identity AS dev"
    )
    DEVICE_ID = "dev.device_id"

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__()
        self.path = Path(path).expanduser()
        self._conn = connect_reader(self.path)
        try:
            version = check_not_newer(self._conn)
            if version < LATEST_VERSION:
                raise SchemaError(
                    f"database schema version {version} is older than {LATEST_VERSION}; "
                    "open it with SessionStore once to migrate it"
                )
        except BaseException:
            self._conn.close()
            raise

    def close(self) -> None:
        """Close the connection (safe to call twice)."""
        with self._lock:
            self._conn.close()

    def _execute_all(self, sql: str, params: tuple[Any, ...]) -> list[tuple[Any, ...]]:
        return list(self._conn.execute(sql, params).fetchall())

    def _execute_one(self, sql: str, params: tuple[Any, ...]) -> tuple[Any, ...] | None:
        row = self._conn.execute(sql, params).fetchone()
        return None if row is None else tuple(row)

    @property
    def device_id(self) -> str:
        """The device this database belongs to."""
        row = self._one("SELECT device_id FROM device_identity WHERE id = 1", ())
        assert row is not None
        return str(row[0])

    def outbox_counts(self) -> dict[str, int]:
        """Items still to be sent to the clinic database, by kind."""
        return {str(kind): int(n) for kind, n in self._all("SELECT kind, COUNT(*) FROM outbox GROUP BY kind")}

    def outbox_problems(self, limit: int = 5) -> list[dict[str, Any]]:
        """Items whose sending failed, most tried first: kind, ref, attempts, the last reason."""
        rows = self._all(
            "SELECT kind, ref, attempts, last_error FROM outbox WHERE attempts > 0 ORDER BY attempts DESC, id LIMIT ?",
            (limit,),
        )
        return [{"kind": r[0], "ref": r[1], "attempts": r[2], "error": r[3]} for r in rows]

    def device_profile(self) -> DeviceProfile:
        """The device's profile (the defaults until one is saved)."""
        row = self._one(
            "SELECT motor_model, firmware, motor_id, angle_offset_rad, direction, torque_scale, zeroed_at"
            " FROM device_profile WHERE id = 1",
            (),
        )
        return DeviceProfile() if row is None else DeviceProfile(*row)


__all__ = ["OVERVIEW_FIELDS", "RAW_DECIMATION_MAX_SAMPLES", "SessionReader"]
