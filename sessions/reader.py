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
from sessions.errors import NotFoundError, SchemaError
from sessions.history import RAW_DECIMATION_MAX_SAMPLES, HistoryQueries
from sessions.plant_models import IdentificationRecord, SubjectModel
from sessions.storage.clinical_reads import ClinicalReads
from sessions.storage.connection import connect_reader
from sessions.storage.migrations import LATEST_VERSION, check_not_newer
from sessions.storage.model_sql import IDENTIFICATION_COLUMNS, MODEL_COLUMNS, identification_from_row, model_from_row
from sessions.storage.overview import OVERVIEW_FIELDS


class SessionReader(HistoryQueries, ClinicalReads):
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

    # -- subject models and identifications ------------------------------------------

    def subject_models(self, subject_id: int) -> list[SubjectModel]:
        """Every version of a subject's model, oldest first (the last is current)."""
        self.get_subject(subject_id)
        rows = self._all(
            f"SELECT {MODEL_COLUMNS} FROM subject_models WHERE subject_id = ? ORDER BY version", (subject_id,)
        )
        return [model_from_row(r) for r in rows]

    def current_model(self, subject_id: int) -> SubjectModel:
        """The current version of a subject's model. Raises :class:`NotFoundError`."""
        row = self._one(
            f"SELECT {MODEL_COLUMNS} FROM subject_models WHERE subject_id = ? ORDER BY version DESC LIMIT 1",
            (subject_id,),
        )
        if row is None:
            raise NotFoundError("model of subject", subject_id)
        return model_from_row(row)

    def get_identification(self, identification_id: int) -> IdentificationRecord:
        """One identification. Raises :class:`NotFoundError`."""
        row = self._one(
            f"SELECT {IDENTIFICATION_COLUMNS} FROM identifications AS i WHERE i.id = ?", (identification_id,)
        )
        if row is None:
            raise NotFoundError("identification", identification_id)
        return identification_from_row(row)

    def list_identifications(
        self, *, session_id: int | None = None, subject_id: int | None = None
    ) -> list[IdentificationRecord]:
        """Identifications of a session or a subject, oldest first."""
        column, value = ("i.session_id", session_id) if session_id is not None else ("i.subject_id", subject_id)
        rows = self._all(
            f"SELECT {IDENTIFICATION_COLUMNS} FROM identifications AS i WHERE {column} = ? ORDER BY i.id", (value,)
        )
        return [identification_from_row(r) for r in rows]

    def outbox_problems(self, limit: int = 5) -> list[dict[str, Any]]:
        """Items whose sending failed, most tried first: kind, ref, attempts, the last reason."""
        rows = self._all(
            "SELECT kind, ref, attempts, last_error FROM outbox WHERE attempts > 0 ORDER BY attempts DESC, id LIMIT ?",
            (limit,),
        )
        return [{"kind": r[0], "ref": r[1], "attempts": r[2], "error": r[3]} for r in rows]

    def outbox_problem_count(self) -> int:
        """How many items failed to be sent at least once and are still queued."""
        row = self._one("SELECT count(*) FROM outbox WHERE attempts > 0", ())
        return int(row[0]) if row is not None else 0

    def device_profile(self) -> DeviceProfile:
        """The device's profile (the defaults until one is saved)."""
        row = self._one(
            "SELECT motor_model, firmware, motor_id, angle_offset_rad, direction, torque_scale, zeroed_at"
            " FROM device_profile WHERE id = 1",
            (),
        )
        return DeviceProfile() if row is None else DeviceProfile(*row)


__all__ = ["OVERVIEW_FIELDS", "RAW_DECIMATION_MAX_SAMPLES", "SessionReader"]
